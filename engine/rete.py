"""Lean fast paths for experta 1.9.4's Rete network: the same matching, less Python.

experta's Rete is pure Python, and most of what it does per fact change is not
matching (measured with cProfile on a 2,000-test run, bench/engine.py):

* the bus node copies the token for *every* fact class of the rule base, and each
  copy re-validates its facts (``all(isinstance(f, Fact) ...)``), only for the
  type test of all classes but one to fail;
* every node activation and every check calls ``logging`` (``MATCHER.debug``,
  ``MATCH.info``/``debug``, ``watchers.worth``): about 1,200 logging calls per test,
  none of which log anything unless ``watch()`` is on;
* a two-input node converts every stored context back into a dict for every
  comparison, and removes tokens from its memories by a linear search.

``install()`` replaces those methods, once per process, with versions that give
the same tokens in the same order to the same children: the bus node hands a
fact only to the type test of its own class (``TypeCheck`` compares
``type(fact) ==``, so no other child would pass it on), tokens are copied without
re-validation, checks and nodes do not log, and ordinary join nodes keep their
memories as insertion-ordered dicts of ready-made contexts (iteration order equal
to experta's lists, removal O(1)).  What changes: experta's ``watch()`` no longer
shows the matcher's MATCH/MATCHER lines (the RULES, FACTS, AGENDA and ACTIVATIONS
watchers are untouched).  Firings are identical; tests/engine/test_rete.py
compares a run with and without the fast paths.
"""

from __future__ import annotations

from collections.abc import Mapping

from knowledge_base.expert import VERSION, rete_token
from knowledge_base.expert import rete_abstract as abstract
from knowledge_base.expert import rete_check as check
from knowledge_base.expert import rete_nodes as nodes

Token = rete_token.Token
TokenInfo = rete_token.TokenInfo

_tuple_new = tuple.__new__
_VALID = Token.TagType.VALID
_INVALID = Token.TagType.INVALID
_installed: dict[str, object] = {}


def _token(tag, data: set, context: dict) -> Token:
    return _tuple_new(Token, (tag, data, context))


def _copy(self: Token) -> Token:
    return _tuple_new(Token, (self.tag, self.data.copy(), self.context.copy()))


def _info(token: Token) -> TokenInfo:
    return _tuple_new(TokenInfo, (frozenset(token.data), frozenset(token.context.items())))


# ------------------------------------------------------------- one input

def _one_activate(self, token):
    return self._activate(_copy(token))


def _two_activate_left(self, token):
    return self._activate_left(_copy(token))


def _two_activate_right(self, token):
    return self._activate_right(_copy(token))


def _feature_activate(self, token):
    if len(token.data) != 1:
        raise ValueError("a feature test takes a token of one fact")
    (fact,) = token.data
    match = self.matcher(fact)
    if match:
        if isinstance(match, Mapping):
            context = token.context
            for key, value in match.items():
                if isinstance(key, tuple):  # negated condition
                    if key[1] in context and context[key[1]] == value:
                        return False
                else:
                    if context.get(key, value) != value:
                        return False
                    if (False, key) in context and context[(False, key)] == value:
                        return False
            context.update(match)
        for child in self.children:
            child.callback(token)


# ---------------------------------------------------------------- checks

def _type_call(self, fact):
    return type(fact) is self.fact_type


def _feature_call(self, data, is_fact=True):
    if is_fact:
        what = self.what
        if isinstance(what, str):
            record = data
            if not what.startswith("__") and not what.endswith("__"):
                try:
                    for p in what.split("__"):
                        if p.isnumeric():
                            p = int(p)
                        record = record[p]
                except (IndexError, KeyError, TypeError):
                    return False
        else:
            try:
                record = data[what]
            except (IndexError, KeyError, TypeError):
                return False
    else:
        record = data
    return self.check(record, self.expected)


def _where_call(self, context):
    return self.test(**{k: context.get(k) for k in self.parameters})


def _fact_capture_call(self, fact):
    return {self.bind: fact}


# ------------------------------------------------------------------ bus

def _children_for(self, fact_type) -> list:
    """The bus node's children that can pass a fact of ``fact_type`` on."""
    table = self.__dict__.get("_by_type")
    if table is None or self.__dict__.get("_by_type_n") != len(self.children):
        table = {}
        self._by_type = table
        self._by_type_n = len(self.children)
    got = table.get(fact_type)
    if got is None:
        got = [c for c in self.children
               if not (isinstance(getattr(c.node, "matcher", None), check.TypeCheck)
                       and c.node.matcher.fact_type != fact_type)]
        table[fact_type] = got
    return got


def _bus_add(self, fact):
    token = _token(_VALID, {fact}, {})
    for child in _children_for(self, type(fact)):
        child.callback(token)


def _bus_remove(self, fact):
    token = _token(_INVALID, {fact}, {})
    for child in _children_for(self, type(fact)):
        child.callback(token)


# -------------------------------------------------------- ordinary join

def _join_reset(self):
    # info -> context as a dict (experta keeps a list of TokenInfo and rebuilds the
    # dict for every comparison).  Insertion order = the list's order.
    self.left_memory = {}
    self.right_memory = {}


def _join(self, token, branch_memory, matching_memory, is_left):
    info = _info(token)
    if token.tag is _VALID:
        branch_memory[info] = dict(info.context)
    else:
        branch_memory.pop(info, None)
    if not matching_memory:
        return
    matcher = self.matcher
    context = token.context
    tag = token.tag
    data = token.data
    children = self.children
    mine = {k: v for k, v in context.items() if isinstance(k, str)}
    for other, other_context in matching_memory.items():
        if is_left:
            match = matcher(context, other_context)
        else:
            match = matcher(other_context, context)
        if match:
            newcontext = dict(mine)
            for k, v in other_context.items():
                if not isinstance(k, tuple):
                    newcontext[k] = v
            newtoken = _token(tag, data | other.data, newcontext)
            for child in children:
                child.callback(newtoken)


def _join_left(self, token):
    _join(self, token, self.left_memory, self.right_memory, True)


def _join_right(self, token):
    _join(self, token, self.right_memory, self.left_memory, False)


def install() -> None:
    """Put the fast paths in place (idempotent); refuse an experta they were not written for."""
    if _installed:
        return
    if VERSION != "1.9.4":
        raise RuntimeError(f"engine/rete.py was written for experta 1.9.4, not {VERSION}")
    patches = [
        (abstract.OneInputNode, "activate", _one_activate),
        (abstract.TwoInputNode, "activate_left", _two_activate_left),
        (abstract.TwoInputNode, "activate_right", _two_activate_right),
        (nodes.FeatureTesterNode, "_activate", _feature_activate),
        (nodes.BusNode, "add", _bus_add),
        (nodes.BusNode, "remove", _bus_remove),
        (nodes.OrdinaryMatchNode, "_reset", _join_reset),
        (nodes.OrdinaryMatchNode, "_activate_left", _join_left),
        (nodes.OrdinaryMatchNode, "_activate_right", _join_right),
        (check.TypeCheck, "__call__", _type_call),
        (check.FeatureCheck, "__call__", _feature_call),
        (check.WhereCheck, "__call__", _where_call),
        (check.FactCapture, "__call__", _fact_capture_call),
        (Token, "copy", _copy),
    ]
    for cls, name, fn in patches:
        _installed[f"{cls.__name__}.{name}"] = cls.__dict__.get(name)
        setattr(cls, name, fn)


def uninstall() -> None:
    """Put experta's own methods back (for the test that compares both)."""
    for key, fn in list(_installed.items()):
        cls_name, name = key.split(".", 1)
        cls = {c.__name__: c for c in (abstract.OneInputNode, abstract.TwoInputNode,
                                       nodes.FeatureTesterNode, nodes.BusNode,
                                       nodes.OrdinaryMatchNode, check.TypeCheck,
                                       check.FeatureCheck, check.WhereCheck,
                                       check.FactCapture, Token)}[cls_name]
        if fn is None:
            delattr(cls, name)
        else:
            setattr(cls, name, fn)
    _installed.clear()
