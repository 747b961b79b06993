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
watchers are untouched).  Firings are identical; tests/engine/inference/test_rete.py
compares a run with and without the fast paths.
"""

from __future__ import annotations

import keyword
import sys
from collections.abc import Mapping

from knowledge_base.expert import (
    NOT,
    TEST,
    VERSION,
    Activation,
    Fact,
    FactList,
    ReteMatcher,
    freeze,
    frozendict,
    rete_token,
    watchers,
)
from knowledge_base.expert import rete_abstract as abstract
from knowledge_base.expert import rete_check as check
from knowledge_base.expert import rete_mixins as mixins
from knowledge_base.expert import rete_nodes as nodes
from knowledge_base.facts import Checked
from knowledge_base.space import Params

_UTILS = sys.modules[nodes.__name__.rsplit(".", 1)[0] + ".utils"]
_RETE = sys.modules[ReteMatcher.__module__]

Token = rete_token.Token
TokenInfo = rete_token.TokenInfo

_tuple_new = tuple.__new__
_VALID = Token.TagType.VALID
_INVALID = Token.TagType.INVALID
_installed: dict[str, object] = {}
_FACTS = watchers.FACTS


def _token(tag, data: set, context: dict) -> Token:
    return _tuple_new(Token, (tag, data, context))


def _copy(self: Token) -> Token:
    return _tuple_new(Token, (self.tag, self.data.copy(), self.context.copy()))


def _info(token: Token) -> TokenInfo:
    return _tuple_new(TokenInfo, (frozenset(token.data), frozenset(token.context.items())))


# ------------------------------------------------------------- one input

# experta copies the token (its fact set and its context) at the entry of every node,
# about 330 copies per test.  Only a feature test that binds a variable writes into a
# token (its context); every other node reads it, and the nodes that keep a token keep
# their own copy of its context (joins, not nodes) or build new tokens (joins).  So a
# token is copied only where it is written, and handed on as it is elsewhere.

def _one_activate(self, token):
    return self._activate(token)


def _two_activate_left(self, token):
    return self._activate_left(token)


def _two_activate_right(self, token):
    return self._activate_right(token)


# With no copy at a node's entry, ``activate`` only passes the token on to ``_activate``:
# a parent is wired to the child's ``_activate`` itself, one Python call less per node.
_ENTRY = {"_one_activate": "_activate", "_two_activate_left": "_activate_left",
          "_two_activate_right": "_activate_right"}


def _add_child(self, node, callback):
    inner = _ENTRY.get(getattr(getattr(callback, "__func__", None), "__name__", ""))
    if inner is not None and getattr(callback, "__self__", None) is node:
        callback = getattr(node, inner)
        if inner == "_activate" and type(node) is nodes.WhereNode and (
                type(node).__dict__.get("_activate") is _where_activate):
            callback = _where_callback(node)
    if node not in self.children:
        self.children.append(mixins.ChildNode(node, callback))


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
            token = _copy(token)
            token.context.update(match)
        for child in self.children:
            child.callback(token)


# ---------------------------------------------------------------- checks

def _type_call(self, fact):
    return type(fact) is self.fact_type


# experta parses a feature test's field name ("a__0__b" is a path into nested values,
# "__x__" the fact itself) at every call; here once per name.
_PATHS: dict = {}
_WHOLE = ()


def _path_of(what) -> tuple:
    if not isinstance(what, str):
        return (what,)
    if what.startswith("__") or what.endswith("__"):
        return _WHOLE
    return tuple(int(p) if p.isnumeric() else p for p in what.split("__"))


def _feature_call(self, data, is_fact=True):
    if is_fact:
        what = self.what
        path = _PATHS.get(what)
        if path is None:
            path = _PATHS[what] = _path_of(what)
        record = data
        try:
            for p in path:
                record = record[p]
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
    """The bus node's children that can pass a fact of ``fact_type`` on (read once per
    fact class, when _alpha_for compiles its function)."""
    return [c for c in self.children
            if not (isinstance(getattr(c.node, "matcher", None), check.TypeCheck)
                    and c.node.matcher.fact_type != fact_type)]


def _bus_add(self, fact):
    _alpha_for(self, type(fact))(_VALID, fact)


def _bus_remove(self, fact):
    _alpha_for(self, type(fact))(_INVALID, fact)


# ------------------------------------------------- compiled alpha network
#
# Below the bus node, each fact class has a tree of feature tests (one node per
# test, each a Python call that copies the token where it binds a variable).  For
# each fact class the tree is compiled once into one generated function: every test
# is an inline ``if``, the variables bound on the way are local variables, and a
# token is built only for a node with a child outside the tree (a join, a not
# node, a conflict set node), with the context experta's copies would have had (the
# same keys in the same order).  Children are called in experta's order, so the
# same tokens reach the same nodes in the same order.  What the compiler does not
# know (a nested field path, a negated or composite constraint, a node class of its
# own) stays a call to that node, which runs as before.

_MISSING = object()
# Types whose values always equal themselves (x != x is False): experta's binding
# test ``context.get(key, value) != value`` refuses a value unequal to itself (a
# NaN), so for other types the generated code asks the same question.
_SELF_EQUAL = frozenset({int, str, bool, type(None)})
# For the alpha network's question (is a value unequal to *itself*?) also the values a
# Candidate binds: a Params (a frozen dataclass: equal when its field tuples are, and a
# tuple equals itself element by element, by identity first) and a frozendict (Mapping
# equality of two dicts made of the same keys and the very same values).  Their ``!=``
# is Python code (for a frozendict, two dicts built per call).
_SELF_EQUAL_ALPHA = _SELF_EQUAL | {frozendict, Params}


def _alpha_for(self, fact_type):
    table = self.__dict__.get("_alpha")
    if table is None or self.__dict__.get("_alpha_n") != len(self.children):
        table = {}
        self._alpha = table
        self._alpha_n = len(self.children)
    fn = table.get(fact_type)
    if fn is None:
        fn = table[fact_type] = _compile_alpha(_children_for(self, fact_type), fact_type)
    return fn


def _inline_kind(child, fact_type):
    """How the compiler inlines ``child`` (a ChildNode), or None: call it as it is."""
    node = child.node
    if type(node) is not nodes.FeatureTesterNode:
        return None
    cb = child.callback
    if getattr(cb, "__self__", None) is not node or getattr(cb, "__func__", None) is not (
            _feature_activate):
        return None
    m = node.matcher
    if type(m) is check.TypeCheck:
        return "type"
    if type(m) is check.FactCapture:
        return "capture"
    if type(m) is not check.FeatureCheck:
        return None
    what = m.what
    if isinstance(what, str) and ("__" in what or what.isnumeric()):
        return None
    name = getattr(m.check, "__name__", "")
    kinds = {"equal_literal": "literal", "wildcard_match": "wild",
             "match_predicate": "predicate"}
    kind = kinds.get(name)
    if kind is None or m.check.__module__ != check.__name__:
        return None
    return kind


def _compile_alpha(children, fact_type):
    consts: dict[str, object] = {"_T": _tuple_new, "_Token": Token, "_MISSING": _MISSING,
                                 "_SELF_EQUAL": _SELF_EQUAL_ALPHA, "_F": frozenset}
    # The token's facts as a frozenset: each node that keeps tokens keys them by
    # frozenset(token.data), which is the same object then, and a join's union of two
    # frozensets is one too (experta: a set, copied at every node).
    lines = ["def alpha(tag, fact):", "    data = _F((fact,))"]
    fields: dict = {}      # field -> local variable holding fact[field] (or _MISSING)
    counter = [0]

    def const(value) -> str:
        name = f"c{len(consts)}"
        consts[name] = value
        return name

    def fresh(prefix: str) -> str:
        counter[0] += 1
        return f"{prefix}{counter[0]}"

    def field_var(what) -> str:
        var = fields.get(what)
        if var is None:
            var = fields[what] = fresh("f")
        return var

    body: list[str] = []

    # A token made in a block serves every node below it in that block that takes the
    # same context (the same keys bound to the same values, in the same order): no node
    # changes a token once made.  ``scope`` maps such a context to its token's variable;
    # a nested block sees its parent's tokens, not the other way round.  A block that
    # hands its own token to a node makes it first, so that the blocks nested before
    # that node take it too.
    def emit(kids, env: list, pad: str, scope: dict) -> None:
        token = None
        if tuple(env) not in scope and any(_inline_kind(c, fact_type) is None for c in kids):
            token = scope[tuple(env)] = fresh("t")
            ctx = ", ".join(f"{const(k)}: {v}" for k, v in env)
            body.append(f"{pad}{token} = _T(_Token, (tag, data, {{{ctx}}}))")
        for child in kids:
            kind = _inline_kind(child, fact_type)
            if kind is None:
                if token is None:
                    sig = tuple(env)
                    token = scope.get(sig)
                    if token is None:
                        token = scope[sig] = fresh("t")
                        ctx = ", ".join(f"{const(k)}: {v}" for k, v in env)
                        body.append(f"{pad}{token} = _T(_Token, (tag, data, {{{ctx}}}))")
                body.append(f"{pad}{const(child.callback)}({token})")
                continue
            node = child.node
            m = node.matcher
            if kind == "type":
                if m.fact_type is fact_type:
                    emit(node.children, env, pad, scope)
                # else: never passes (the bus hands a fact to its own class's test only)
                continue
            if kind == "capture":
                bind_value(m.bind, "fact", node, env, pad, scope, same=fact_equal)
                continue
            var = field_var(m.what)
            exp = m.expected
            bind = exp.__bind__
            if kind == "literal":
                test = f"{const(exp.value)} == {var}"
            elif kind == "predicate":
                test = f"{const(exp.match)}({var})"
            else:
                test = None
            cond = f"{var} is not _MISSING" + (f" and {test}" if test else "")
            body.append(f"{pad}if {cond}:")
            mark = len(body)
            if bind is None:
                emit(node.children, env, pad + "    ", dict(scope))
            else:
                bind_value(bind, var, node, env, pad + "    ", dict(scope))
            if len(body) == mark:
                body.append(f"{pad}    pass")

    # A fact equals itself (Fact.__eq__ is dict equality, which takes identical
    # values as equal), unless its class says otherwise.
    fact_equal = fact_type.__eq__ is Fact.__eq__ and fact_type.__ne__ is dict.__ne__

    def bind_value(key, value: str, node, env: list, pad: str, scope: dict,
                   same: bool = False) -> None:
        # experta: refused if context.get(key, value) != value; else the context gains
        # key = value (in its place if it was bound already).
        keys = [k for k, _ in env]
        if key in keys:
            i = keys.index(key)
            test = f"not ({env[i][1]} != {value})"
            new_env = env[:i] + [(key, value)] + env[i + 1:]
        else:
            test = None if same else (
                f"(type({value}) in _SELF_EQUAL or not ({value} != {value}))")
            new_env = env + [(key, value)]
        inner = pad
        if test is not None:
            body.append(f"{pad}if {test}:")
            inner = pad + "    "
        mark = len(body)
        emit(node.children, new_env, inner, scope if test is None else dict(scope))
        if len(body) == mark and test is not None:
            body.append(f"{inner}pass")

    emit(children, [], "    ", {})
    # A field a Checked fact leaves out reads as its default (Checked.__missing__, a
    # Python call per read): here the default itself, where the class has one.
    defaults = (fact_type._defaults if getattr(fact_type, "__missing__", None) is (
        Checked.__missing__) else {})
    for what, var in fields.items():
        if isinstance(what, str) and what in defaults:
            key = const(what)
            lines.append(f"    {var} = fact[{key}] if {key} in fact else "
                         f"{const(defaults[what])}")
            continue
        lines += ["    try:", f"        {var} = fact[{const(what)}]",
                  "    except (IndexError, KeyError, TypeError):", f"        {var} = _MISSING"]
    lines += body
    source = "\n".join(lines) + "\n"
    namespace = dict(consts)
    exec(compile(source, f"<alpha network of {fact_type.__name__}>", "exec"), namespace)
    fn = namespace["alpha"]
    fn.source = source
    return fn


# -------------------------------------------------------- ordinary join
#
# experta compares a token with every token of the other memory.  The match is
# SameContextCheck: two contexts match unless a variable both bind has different
# values (or a negated binding forbids the value).  So only the tokens of the other
# memory with the same values of the shared variables can match: the memories are
# indexed by those values, and the rest of the memory is never looked at.  The
# variables a port's tokens bind are fixed by the rule (the patterns above it); a
# token that binds another set, or a value that cannot be hashed, turns the index
# off for that node, and the node scans as experta does.  Buckets keep the
# memory's insertion order, so matches go to the children in experta's order.

_OFF = False


# A join's memories are keyed by the token's facts alone where the facts identify the
# token as experta's (facts, context) TokenInfo does, without hashing its context
# (values such as Params, whose hash is Python code).  They do when every rule below
# the node is made of patterns of distinct fact classes (and TESTs, and NOTs of one
# pattern): each fact of a token then sits in the one pattern of its class, so the
# context bound from the facts is the same whatever way the token came.  Two patterns
# of one class (``F(x=MATCH.a), F(x=MATCH.b)``) join the facts {f1, f2} twice, with
# a=1, b=2 and with a=2, b=1: there the node keys its memories by TokenInfo, as
# experta does, and takes the general path (_join).

def _rule_keyed_by_facts(rule) -> bool:
    """True when a token of ``rule`` is identified by its facts (see above)."""
    seen = set()
    for ce in rule:
        if isinstance(ce, TEST):
            continue
        if isinstance(ce, NOT):
            if len(ce) == 1 and isinstance(ce[0], Fact):
                continue
            return False
        if isinstance(ce, Fact):
            if type(ce) in seen:
                return False
            seen.add(type(ce))
            continue
        return False  # OR, AND, EXISTS, FORALL, ...: not looked into
    return True


def _keyed_by_facts(node) -> bool:
    """True when every rule whose conflict set node lies below ``node`` is keyed by
    facts (asked once per node, when tokens flow: the network is wired by then)."""
    got = node.__dict__.get("_by_facts")
    if got is None:
        rules, stack, seen = [], [node], set()
        while stack:
            n = stack.pop()
            if id(n) in seen:
                continue
            seen.add(id(n))
            if isinstance(n, nodes.ConflictSetNode):
                rules.append(n.rule)
            stack.extend(c.node for c in n.children)
        got = node._by_facts = bool(rules) and all(_rule_keyed_by_facts(r) for r in rules)
    return got


def _join_reset(self):
    self.left_memory = {}    # the token's facts (or TokenInfo) -> context (built once)
    self.right_memory = {}
    self._keys = [None, None]   # the context keys of each port, once seen
    self._shared = None         # the shared variables, () if none
    self._index = None          # [left index, right index], or _OFF
    self._fast = False          # True: the fast path serves this node (_join_entry)
    self._plain = [True, True]  # every key indexed on that port plain (_SELF_EQUAL)


def _bucket_key(context, shared):
    return tuple([context[k] for k in shared])


def _index_on(self):
    """Build the two indexes once both ports have seen a token; False if no use."""
    left, right = self._keys
    shared = tuple(sorted(k for k in left & right if isinstance(k, str)))
    self._shared = shared
    if not shared:
        # No index to keep: every pair matches (when no port binds a negated variable).
        self._index = _OFF
        self._fast = all(isinstance(k, str) for k in left | right) and _keyed_by_facts(self)
        return
    try:
        idx = [{}, {}]
        for side, mem in ((0, self.left_memory), (1, self.right_memory)):
            for info, ctx in mem.items():
                idx[side].setdefault(_bucket_key(ctx, shared), {})[info] = ctx
    except (TypeError, KeyError):
        self._index = _OFF
        return
    self._index = idx
    # The fast path needs no negated binding on either port (SameContextCheck then
    # compares the shared variables only, which the index has already matched).
    self._fast = all(isinstance(k, str) for k in left | right) and _keyed_by_facts(self)
    self._plain = [all(type(v) in _SELF_EQUAL for key in idx[side] for v in key)
                   for side in (0, 1)]


def _join(self, token, side: int):
    context = token.context
    keyed = self.__dict__.get("_by_facts")
    if keyed is None:
        keyed = _keyed_by_facts(self)
    info = frozenset(token.data) if keyed else _info(token)
    mem, other = ((self.left_memory, self.right_memory) if side == 0
                  else (self.right_memory, self.left_memory))
    valid = token.tag is _VALID
    # A token's context is never changed once made (a node that binds copies it), so
    # the memory keeps the context itself.
    if valid:
        mem[info] = context
        stored = context
    else:
        stored = mem.pop(info, None)
    index = self._index
    key = None
    if index is not _OFF:
        keys = self._keys[side]
        if keys is None:
            self._keys[side] = frozenset(context)
        elif keys != context.keys():
            self._index = index = _OFF
            self._fast = False
        if index is None and self._keys[1 - side] is not None:
            _index_on(self)
            index = self._index
        elif index:
            try:
                key = _bucket_key(context, self._shared)
                if valid:
                    index[side].setdefault(key, {})[info] = stored
                elif stored is not None:
                    bucket = index[side].get(key)
                    if bucket is not None:
                        bucket.pop(info, None)
                        if not bucket:
                            del index[side][key]
            except (TypeError, KeyError):
                self._index = index = _OFF
                self._fast = False
                key = None
    if index:
        candidates = index[1 - side].get(
            key if key is not None else _bucket_key(context, self._shared))
        if not candidates:
            return
    else:
        candidates = other
        if not candidates:
            return
    matcher = self.matcher
    tag = token.tag
    data = token.data
    children = self.children
    mine = None
    for other_key, other_context in candidates.items():
        if side == 0:
            match = matcher(context, other_context)
        else:
            match = matcher(other_context, context)
        if match:
            if mine is None:
                mine = {k: v for k, v in context.items() if isinstance(k, str)}
            newcontext = dict(mine)
            for k, v in other_context.items():
                if not isinstance(k, tuple):
                    newcontext[k] = v
            newtoken = _token(tag, data | (other_key if keyed else other_key.data),
                              newcontext)
            for child in children:
                child.callback(newtoken)


# Once a node's index is on and neither port binds a negated variable, a token
# takes the fast path: the same memories, index and children's tokens, in the same
# order, with less Python.  A token the index cannot take (another set of context
# keys, an unhashable value) goes back to _join, which turns the index off as before.
# SameContextCheck is asked only where the index's answer could differ from it: the
# index matched the shared values by ``==`` (tuple equality), and for values whose
# types are all _SELF_EQUAL on both ports ``==`` and SameContextCheck's ``!=`` agree;
# every key a port has indexed is remembered as plain or not (_plain).  With no
# negated key anywhere, the new context is experta's: the token's own context, then
# the other's values (in the token's key order, shared keys taking the other's value).

def _join_entry(side: int):
    """A join node's entry on port ``side`` (0 left, 1 right): the fast path (an indexed
    join, or a cross join when the ports share no variable) for a node it serves, the
    general path (_join) otherwise.  One function per port, so that a token reaches the
    join's work in one call."""
    other_side = 1 - side
    left = side == 0

    def entry(self, token):
        if not self._fast:
            return _join(self, token, side)
        context = token.context
        if context.keys() != self._keys[side]:
            self._fast = False
            return _join(self, token, side)
        shared = self._shared
        if not shared:
            # A cross join: each token matches every token of the other memory
            # (SameContextCheck compares nothing), in its insertion order.
            info = frozenset(token.data)
            if left:
                mem, other = self.left_memory, self.right_memory
            else:
                mem, other = self.right_memory, self.left_memory
            tag = token.tag
            if tag is _VALID:
                mem[info] = context
            else:
                mem.pop(info, None)
            if not other:
                return
            data = token.data
            children = self.children
            for other_facts, other_context in other.items():
                newtoken = _tuple_new(Token, (tag, data | other_facts,
                                              {**context, **other_context}))
                for child in children:
                    child.callback(newtoken)
            return
        try:
            if len(shared) == 1:
                v = context[shared[0]]
                key = (v,)
                hash(key)
                plain = type(v) in _SELF_EQUAL
            else:
                key = tuple([context[k] for k in shared])
                hash(key)
                plain = True
                for v in key:
                    if type(v) not in _SELF_EQUAL:
                        plain = False
                        break
        except TypeError:
            self._fast = False
            return _join(self, token, side)
        info = frozenset(token.data)
        index = self._index
        mem = self.left_memory if left else self.right_memory
        mine = index[side]
        tag = token.tag
        if tag is _VALID:
            mem[info] = context
            bucket = mine.get(key)
            if bucket is None:
                mine[key] = {info: context}
            else:
                bucket[info] = context
            if not plain:
                self._plain[side] = False
        elif mem.pop(info, None) is not None:
            bucket = mine.get(key)
            if bucket is not None:
                bucket.pop(info, None)
                if not bucket:
                    del mine[key]
        candidates = index[other_side].get(key)
        if not candidates:
            return
        data = token.data
        children = self.children
        if plain and self._plain[other_side]:
            for other_facts, other_context in candidates.items():
                newtoken = _tuple_new(Token, (tag, data | other_facts,
                                              {**context, **other_context}))
                for child in children:
                    child.callback(newtoken)
            return
        matcher = self.matcher
        for other_facts, other_context in candidates.items():
            if left:
                match = matcher(context, other_context)
            else:
                match = matcher(other_context, context)
            if match:
                newtoken = _tuple_new(Token, (tag, data | other_facts,
                                              {**context, **other_context}))
                for child in children:
                    child.callback(newtoken)

    entry.__name__ = entry.__qualname__ = ("_join_left", "_join_right")[side]
    return entry


_join_left = _join_entry(0)
_join_right = _join_entry(1)


# ------------------------------------------------------------- not node
#
# The same counting as experta's NotNode, with the right memory as a dict (removal
# O(1) instead of a list search) and contexts kept as they are.  When the two ports
# share no variable (``NOT(Candidate(well_tested=True))`` under an Episode), every
# right token matches every left one, so the count is the right memory's size.

def _not_reset(self):
    self.left_memory = {}    # the token's facts (or TokenInfo) -> count of matching right tokens
    self._left_ctx = {}      # the same key -> context
    self.right_memory = {}   # the token's facts (or TokenInfo) -> context
    self._keys = [None, None]
    self._trivial = None     # True: no shared or negated variable between the ports


def _not_trivial(self):
    left, right = self._keys
    if left is None or right is None:
        return False
    if self._trivial is None:
        negated = {k[1] for k in right if isinstance(k, tuple)}
        self._trivial = not (left & right) and not (left & negated) and all(
            isinstance(k, str) for k in left)
    return self._trivial


def _not_see(self, side: int, context) -> None:
    keys = self._keys[side]
    if keys is None:
        self._keys[side] = frozenset(context)
        self._trivial = None
    elif keys != context.keys():
        self._trivial = False
        self._keys[side] = frozenset(context) | keys


# Both memories are keyed by the token's facts where they identify it (see _join_reset),
# by TokenInfo elsewhere.  A left token a right change lets through again is made of its
# facts and its context as they came (experta rebuilds the context from its TokenInfo,
# in the frozenset's order: the same items; no node changes a context once made).
# _not_see and _not_trivial are asked only when their answer may have changed.

def _not_left(self, token):
    context = token.context
    keyed = self.__dict__.get("_by_facts")
    if keyed is None:
        keyed = _keyed_by_facts(self)
    info = frozenset(token.data) if keyed else _info(token)
    right = self.right_memory
    keys = self._keys[0]
    if keys is None or keys != context.keys():
        _not_see(self, 0, context)
    if not right:
        if token.tag is _VALID:
            self.left_memory[info] = 0
            self._left_ctx[info] = context
        else:
            del self.left_memory[info]
            self._left_ctx.pop(info, None)
        for child in self.children:
            child.callback(token)
        return
    trivial = self._trivial
    if trivial is None:
        trivial = _not_trivial(self)
    matcher = self.matcher
    if token.tag is _VALID:
        if trivial:
            count = len(right)
        else:
            count = 0
            for right_context in right.values():
                if matcher(context, right_context):
                    count += 1
        if count == 0:
            for child in self.children:
                child.callback(token)
        self.left_memory[info] = count
        self._left_ctx[info] = context
    else:
        count = 0
        if trivial:
            count = 1
        else:
            for right_context in right.values():
                if matcher(context, right_context):
                    count = 1
                    break
        if count == 0:
            for child in self.children:
                child.callback(token)
        del self.left_memory[info]
        self._left_ctx.pop(info, None)


def _not_right(self, token):
    context = token.context
    keyed = self.__dict__.get("_by_facts")
    if keyed is None:
        keyed = _keyed_by_facts(self)
    info = frozenset(token.data) if keyed else _info(token)
    keys = self._keys[1]
    if keys is None or keys != context.keys():
        _not_see(self, 1, context)
    if token.tag is _VALID:
        self.right_memory[info] = context
        inc = 1
    else:
        inc = -1
        del self.right_memory[info]   # experta: list.remove, ValueError if absent
    matcher = self.matcher
    left_memory = self.left_memory
    trivial = self._trivial
    if trivial is None:
        trivial = _not_trivial(self)
    for left, left_context in self._left_ctx.items():
        if trivial or matcher(left_context, context):
            left_memory[left] += inc
            newcount = left_memory[left]
            if (newcount == 0 and inc == -1) or (newcount == 1 and inc == 1):
                facts = left if keyed else left.data
                newtoken = _token(_VALID if inc == -1 else _INVALID, facts, left_context)
                for child in self.children:
                    child.callback(newtoken)


# ------------------------------------------------------ conflict set node
#
# experta builds a TokenInfo and an Activation for every token that reaches a rule's
# conflict set node, and hashes the activation (two frozensets) at every set
# operation.  Here the activation is built only when the node's memory changes, and
# its hash, experta's formula, is computed once.

class _Activation(Activation):
    """experta's Activation with its hash computed once (its rule, facts and context
    never change once it is made)."""

    def __hash__(self):
        h = self.__dict__.get("_h")
        if h is None:
            ctx = self.__dict__.get("_ctx")
            if ctx is None:
                ctx = self._ctx = frozenset(self.context.items())
            h = self._h = hash((self.rule, self._data, ctx))
        return h


def _activation(rule, info) -> _Activation:
    act = _Activation.__new__(_Activation)
    act.rule = rule
    act.facts = set(info.data)
    act.key = None
    context = {k: v for k, v in info.context if isinstance(k, str)}
    act.context = context
    # frozenset(facts) and frozenset(context.items()), experta's hash's parts (the
    # token's, when its context holds no negated binding); the agenda reads _ctx too.
    act._data = info.data
    act._ctx = info.context if len(context) == len(info.context) else frozenset(
        context.items())
    return act


# Where the facts identify a token (_keyed_by_facts: every rule of ours), the node keeps
# its memory and its news by the token's facts: the memory a set of them, the news two
# dicts from them to activations (experta: sets of activations, hashed by rule, facts
# and context, the rule's hash a tuple of its patterns').  An activation is then made
# once per change of the memory, and what experta's set operations do is one dict
# look-up: a token back in the memory in the pass that took it out cancels the
# removal, and the other way round.  The news go out in insertion order, not set
# order; the agenda's order does not depend on it (every rule has its own salience,
# and two activations of one rule have different facts: agenda.py).

class _FactActivation(_Activation):
    """An activation of a rule whose tokens its facts identify.  Its bindings (experta's
    context without negated keys) are made when first read: most activations are
    cancelled before they fire, and only a firing reads them."""

    @property
    def context(self) -> dict:
        d = self.__dict__
        got = d.get("_context")
        if got is None:
            got = d["_context"] = {k: v for k, v in d["_raw"].items() if isinstance(k, str)}
        return got

    @context.setter
    def context(self, value: dict) -> None:
        self.__dict__["_context"] = value


def _fact_activation(rule, data: frozenset, context: dict) -> _Activation:
    act = _FactActivation.__new__(_FactActivation)
    d = act.__dict__
    d["rule"] = rule
    d["facts"] = set(data)
    d["key"] = None
    d["_raw"] = context     # a token's context never changes once made
    d["_data"] = data
    d["_by_facts"] = True   # the agenda identifies it by rule and facts
    return act


def _csn_keyed(csn) -> bool:
    got = csn.__dict__.get("_by_facts")
    if got is None:
        got = csn._by_facts = _rule_keyed_by_facts(csn.rule)
        csn._added, csn._removed = {}, {}
    return got


def _csn_activate(self, token):
    d = self.__dict__
    keyed = d.get("_by_facts")
    if keyed is None:
        keyed = _csn_keyed(self)
    if not keyed:
        return _csn_activate_info(self, token)
    data = frozenset(token.data)
    if token.tag is _VALID:
        memory = self.memory
        if data in memory:
            return
        memory.add(data)
        removed = self._removed
        if data in removed:
            del removed[data]
        else:
            if not d.get("_listed", True):   # _news(self)
                self._listed = True
                self._dirty.append(self)
            self._added[data] = _fact_activation(self.rule, data, token.context)
    else:
        self.memory.remove(data)   # experta: KeyError if absent, as there
        added = self._added
        if data in added:
            del added[data]
        else:
            if not d.get("_listed", True):   # _news(self)
                self._listed = True
                self._dirty.append(self)
            self._removed[data] = _fact_activation(self.rule, data, token.context)


def _csn_activate_info(self, token):
    info = _info(token)
    if token.tag is _VALID:
        memory = self.memory
        if info not in memory:
            memory.add(info)
            activation = _activation(self.rule, info)
            if activation in self.removed:
                self.removed.remove(activation)
            else:
                _news(self)
                self.added.add(activation)
    else:
        try:
            self.memory.remove(info)   # experta: a set; KeyError if absent, as there
        except ValueError:
            pass
        else:
            activation = _activation(self.rule, info)
            if activation in self.added:
                self.added.remove(activation)
            else:
                _news(self)
                self.removed.add(activation)


def _news(csn) -> None:
    """Put ``csn`` on its matcher's list of nodes with news (see _matcher_changes)."""
    if not csn.__dict__.get("_listed", True):
        csn._listed = True
        csn._dirty.append(csn)


# ------------------------------------------------------------- where node
#
# A TEST's function is called with the context's values of its parameters; experta
# builds the keyword dict at every call.  Here a function generated once per test
# passes them directly, by keyword, as experta does.

_WHERE: dict = {}


def _where_function(test, parameters):
    fn = _WHERE.get(test)
    if fn is None:
        names = list(parameters)
        if all(n.isidentifier() and not keyword.iskeyword(n) for n in names):
            args = ", ".join(f"{n}=ctx_get({n!r})" for n in names)
            source = f"def where(ctx):\n    ctx_get = ctx.get\n    return test({args})\n"
            namespace = {"test": test}
            exec(compile(source, "<where test>", "exec"), namespace)
            fn = namespace["where"]
        else:
            def fn(ctx, test=test, names=names):
                return test(**{k: ctx.get(k) for k in names})
        _WHERE[test] = fn
    return fn


_WHERE_MAKERS: dict = {}


def _where_callback(node):
    """A WHERE node's entry, its test fetched once: test the token's context, and pass
    the token on to the node's children (read at each call: they are wired later).
    For a WhereCheck whose parameters are plain names, one generated function calls
    the test with the context's values by keyword, as _where_function does."""
    m = node.matcher
    if type(m) is check.WhereCheck:
        names = tuple(m.parameters)
        if all(n.isidentifier() and not keyword.iskeyword(n) for n in names):
            make = _WHERE_MAKERS.get(names)
            if make is None:
                args = ", ".join(f"{n}=ctx_get({n!r})" for n in names)
                source = ("def make(test, node):\n"
                          "    def where(token):\n"
                          "        ctx_get = token.context.get\n"
                          f"        if test({args}):\n"
                          "            for child in node.children:\n"
                          "                child.callback(token)\n"
                          "    return where\n")
                namespace: dict = {}
                exec(compile(source, "<where node>", "exec"), namespace)
                make = _WHERE_MAKERS[names] = namespace["make"]
            return make(m.test, node)
    test = _where_function(m.test, m.parameters) if type(m) is check.WhereCheck else m

    def where(token):
        if test(token.context):
            for child in node.children:
                child.callback(token)

    return where


def _where_activate(self, token):
    fn = self.__dict__.get("_test")
    if fn is None:
        m = self.matcher
        if type(m) is check.WhereCheck:
            fn = _where_function(m.test, m.parameters)
        else:
            fn = m
        self._test = fn
    if fn(token.context):
        for child in self.children:
            child.callback(token)


# ------------------------------------------------------- matcher, facts
#
# After each pass experta asks every conflict-set node (one per rule) for its news,
# and each hands over two sets and makes two new ones, though one or two nodes have
# any.  Here only a node with news is asked, in the same node order, so the same
# activations come back in the same order: a node puts itself on a list when it gets
# news, and the list is read in node order.

def _rank(csn) -> int:
    return csn._rank


def _matcher_changes(self, adding=None, deleting=None):
    dirty = self.__dict__.get("_dirty")
    if dirty is None:
        # Each conflict set node learns its place and the list to join when it gets
        # news (_csn_activate), before the first fact reaches the network.
        dirty = self._dirty = []
        for i, csn in enumerate(self._get_conflict_set_nodes()):
            csn._rank = i
            csn._dirty = dirty
            csn._listed = False
    # The bus node's add and remove (_bus_add, _bus_remove), a call less per fact.
    root = self.root_node
    # Each fact class's compiled network from the bus node's table (_alpha_for: built
    # when a class is first seen, or anew when the bus node has other children).
    table = root.__dict__.get("_alpha")
    if table is None or root.__dict__.get("_alpha_n") != len(root.children):
        table = None
    if deleting is not None:
        for deleted in deleting:
            fn = table.get(type(deleted)) if table is not None else None
            if fn is None:
                fn = _alpha_for(root, type(deleted))
            fn(_INVALID, deleted)
    if adding is not None:
        for added in adding:
            fn = table.get(type(added)) if table is not None else None
            if fn is None:
                fn = _alpha_for(root, type(added))
            fn(_VALID, added)
    added: list = []
    removed: list = []
    if dirty:
        if len(dirty) > 1:
            dirty.sort(key=_rank)
        for csn in dirty:
            csn._listed = False
            if csn.__dict__.get("_by_facts"):
                if csn._added:
                    added.extend(csn._added.values())
                    csn._added = {}
                if csn._removed:
                    removed.extend(csn._removed.values())
                    csn._removed = {}
            elif csn.added or csn.removed:
                c_added, c_removed = csn.get_activations()
                added.extend(c_added)
                removed.extend(c_removed)
        dirty.clear()
    return added, removed


# experta freezes every value put in a fact (dicts, lists and sets become frozen ones)
# through a singledispatch whose default asks ``isinstance(value, Hashable)``, an ABC
# check; the values most fields hold are returned as they are, which is what freeze
# returns for them too.
_PLAIN = frozenset({int, float, str, bool, type(None), tuple})
# freeze's default returns a hashable value as it is: a Params (a frozen dataclass) too.
_AS_FROZEN = _PLAIN | {Params}


def _fact_setitem(self, key, value):
    if dict.get(self, "__factid__") is None:
        dict.__setitem__(self, key, value if type(value) in _AS_FROZEN else freeze(value))
    else:
        raise RuntimeError("A fact can't be modified after declaration.")


# experta's freeze of a dict or a frozendict builds a frozendict of its items, each value
# frozen through the singledispatch again, at every copy of a fact that holds one (a
# Candidate's diagnostics: about 20 values).  Where every value is one freeze returns as
# it is, the result is the frozendict of the same items in the same order; a frozendict
# of such values is then equal to it, and is used as it is.
_FREEZE_DICT = None


def _freeze_mapping(obj):
    for v in obj.values():
        if type(v) not in _AS_FROZEN:
            return _FREEZE_DICT(obj)
    if type(obj) is frozendict:
        return obj
    return frozendict(obj)


# experta's fact list identifies a fact by a frozenset of its class and items, built at
# its declare and again at its retract; a declared fact never changes, so the one made
# at its declare is kept for its retract.

def _fact_id(fact):
    got = fact.__dict__.get("_fact_id")
    if got is not None:
        return got
    plain = getattr(fact, "plain_keys", None)
    if plain is not None and plain():
        # Every key a field name (knowledge_base/facts.py): no special key to leave out.
        return frozenset([fact.__class__, *fact.items()])
    return frozenset([fact.__class__] + [(k, v) for k, v in fact.items()
                                         if not (isinstance(k, str) and k.startswith("__")
                                                 and k.endswith("__"))])


# experta's Fact.__hash__ keeps the hash of the fact's items in ``_hash``, and finds it
# missing the first time by catching AttributeError (an exception per new fact): the
# same value, kept in the same place, looked for in the instance's dict.

def _fact_hash(self):
    d = self.__dict__
    h = d.get("_hash")
    if h is None:
        h = d["_hash"] = hash(frozenset(self.items()))
    return h


def _factlist_declare(self, fact):
    if not isinstance(fact, Fact):
        raise ValueError('The fact must descend the Fact class.')
    fact.validate()
    fact_id = _fact_id(fact)
    if self.duplication or fact_id not in self.reference_counter:
        idx = self.last_index
        dict.__setitem__(fact, "__factid__", idx)   # what the __factid__ setter does
        self[idx] = fact
        self.last_index += 1
        self.added.append(fact)
        self.reference_counter[fact_id] += 1
        fact.__dict__["_fact_id"] = fact_id
        _FACTS.info(" ==> %s: %r", fact, fact)
        return fact
    return None


# ------------------------------------------------------------ wiring rules
#
# experta wires each rule's beta network with a singledispatch function made anew per
# rule: eight registrations, each clearing its dispatch cache, and a method resolution
# order composed at each first dispatch on a type (about 20 ms of a run's 60 ms of
# network building, a fixed cost of every run).  The same wiring with the type's
# handler found once per class: the first of the class's MRO that experta registers
# (none is an ABC, so that is singledispatch's choice).

_WIRE_KINDS: dict = {}


def _wire_kind(cls) -> str:
    kind = _WIRE_KINDS.get(cls)
    if kind is None:
        u = _UTILS
        order = ((u.TEST, "test"), (u.FORALL, "forall"), (u.EXISTS, "exists"),
                 (u.Rule, "and"), (u.AND, "and"), (u.OR, "or"), (u.Fact, "fact"),
                 (u.NOT, "not"))
        registered = dict(order)
        kind = next((registered[c] for c in cls.__mro__ if c in registered), "")
        _WIRE_KINDS[cls] = kind
    return kind


def _wire_rule(rule, alpha_terminals, lhs=None):
    """experta's rete.utils.wire_rule, node for node and child for child."""
    u = _UTILS
    if lhs is None:
        lhs = rule

    def wire(elem):
        kind = _wire_kind(type(elem))
        if kind == "test":
            return u.WhereNode(u.WhereCheck(elem[0]))
        if kind == "forall":
            leader = elem[0]
            followers = elem[1:]
            initial_fact_node = wire(u.InitialFact())
            leader_node = wire(leader)
            followers_node = wire(u.AND(*followers))
            not_node_1 = u.NotNode(u.SameContextCheck())
            not_node_2 = u.NotNode(u.SameContextCheck())
            followers_node.add_child(not_node_1, not_node_1.activate_right)
            leader_node.add_child(not_node_1, not_node_1.activate_left)
            not_node_1.add_child(not_node_2, not_node_2.activate_right)
            initial_fact_node.add_child(not_node_2, not_node_2.activate_left)
            return not_node_2
        if kind == "exists":
            condition_node = wire(elem[0])
            initial_fact_node = wire(u.InitialFact())
            not_node_1 = u.NotNode(u.SameContextCheck())
            not_node_2 = u.NotNode(u.SameContextCheck())
            condition_node.add_child(not_node_1, not_node_1.activate_right)
            initial_fact_node.add_child(not_node_1, not_node_1.activate_left)
            initial_fact_node.add_child(not_node_2, not_node_2.activate_left)
            not_node_1.add_child(not_node_2, not_node_2.activate_right)
            return not_node_2
        if kind == "and":
            if len(elem) == 1:
                if isinstance(elem[0], u.Fact):
                    return alpha_terminals[elem[0]]
                return wire(elem[0])
            current_node = None
            for f, s in zip(elem, elem[1:]):
                if isinstance(s, u.TEST):
                    if current_node is None:
                        current_node = wire(f)
                    new_node = wire(s)
                    current_node.add_child(new_node, new_node.activate)
                    current_node = new_node
                else:
                    node_cls = u.NotNode if isinstance(s, u.NOT) else u.OrdinaryMatchNode
                    if current_node is None:
                        current_node = node_cls(u.SameContextCheck())
                        left_branch = wire(f)
                        right_branch = wire(s)
                    else:
                        left_branch = current_node
                        right_branch = wire(s)
                        current_node = node_cls(u.SameContextCheck())
                    left_branch.add_child(current_node, current_node.activate_left)
                    right_branch.add_child(current_node, current_node.activate_right)
            return current_node
        if kind == "or":
            raise SyntaxError("You can't use an OR clause inside FORALL or EXISTS")
        if kind == "fact":
            return alpha_terminals[elem]
        if kind == "not":
            return alpha_terminals[elem[0]]
        raise TypeError(f"Unknown type {type(elem)}")

    last_node = wire(lhs)
    conflict_set_node = u.ConflictSetNode(rule)
    last_node.add_child(conflict_set_node, conflict_set_node.activate)


def install() -> None:
    """Put the fast paths in place (idempotent); refuse an experta they were not written for."""
    if _installed:
        return
    if VERSION != "1.9.4":
        raise RuntimeError(f"engine/inference/rete.py was written for experta 1.9.4, not {VERSION}")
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
        (nodes.NotNode, "_reset", _not_reset),
        (nodes.NotNode, "_activate_left", _not_left),
        (nodes.NotNode, "_activate_right", _not_right),
        (nodes.ConflictSetNode, "_activate", _csn_activate),
        (nodes.WhereNode, "_activate", _where_activate),
        (mixins.AnyChild, "add_child", _add_child),
        (check.TypeCheck, "__call__", _type_call),
        (check.FeatureCheck, "__call__", _feature_call),
        (check.WhereCheck, "__call__", _where_call),
        (check.FactCapture, "__call__", _fact_capture_call),
        (Token, "copy", _copy),
        (ReteMatcher, "changes", _matcher_changes),
        (Fact, "__setitem__", _fact_setitem),
        (Fact, "__hash__", _fact_hash),
        (FactList, "declare", _factlist_declare),
        (FactList, "_get_fact_id", staticmethod(_fact_id)),
    ]
    for cls, name, fn in patches:
        _installed[f"{cls.__name__}.{name}"] = cls.__dict__.get(name)
        setattr(cls, name, fn)
    _installed["wire_rule"] = _RETE.wire_rule
    _RETE.wire_rule = _wire_rule
    global _FREEZE_DICT
    _FREEZE_DICT = freeze.registry[dict]
    freeze.register(dict, _freeze_mapping)
    freeze.register(frozendict, _freeze_mapping)


def uninstall() -> None:
    """Put experta's own methods back (for the test that compares both)."""
    if _FREEZE_DICT is not None:
        freeze.register(dict, _FREEZE_DICT)
        freeze.register(frozendict, _FREEZE_DICT)
    wire = _installed.pop("wire_rule", None)
    if wire is not None:
        _RETE.wire_rule = wire
    for key, fn in list(_installed.items()):
        cls_name, name = key.split(".", 1)
        cls = {c.__name__: c for c in (abstract.OneInputNode, abstract.TwoInputNode,
                                       mixins.AnyChild,
                                       nodes.FeatureTesterNode, nodes.BusNode,
                                       nodes.OrdinaryMatchNode, nodes.NotNode,
                                       nodes.ConflictSetNode, nodes.WhereNode,
                                       check.TypeCheck,
                                       check.FeatureCheck, check.WhereCheck,
                                       check.FactCapture, Token, ReteMatcher,
                                       Fact, FactList)}[cls_name]
        if fn is None:
            delattr(cls, name)
        else:
            setattr(cls, name, fn)
    _installed.clear()
