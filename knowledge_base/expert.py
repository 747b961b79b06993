"""The one place TEACHER imports experta.

experta 1.9.4 is the only release of the rule engine the user chose.  It pins
frozendict 1.2, whose class statement still refers to ``collections.Mapping``,
an alias Python 3.10 removed, so ``import experta`` fails on a current Python.
We put the alias back before the first import.  experta also calls
``logging.basicConfig()`` when imported, which would silently disable the
application's own logging configuration; we undo that right after.

Everything else in TEACHER imports experta's names from here, never from
experta itself (see ../shared/EXPERTA.md).
"""

from __future__ import annotations

import collections
import collections.abc
import logging

# frozendict 1.2 (pinned by experta 1.9.4) subclasses collections.Mapping.
collections.Mapping = collections.abc.Mapping  # type: ignore[attr-defined]

_root = logging.getLogger()
_handlers_before = list(_root.handlers)

import experta  # noqa: E402
from experta import (  # noqa: E402
    AND,
    AS,
    EXISTS,
    FORALL,
    MATCH,
    NOT,
    OR,
    TEST,
    DefFacts,
    Fact,
    Field,
    KnowledgeEngine,
    L,
    P,
    Rule,
    W,
    watchers,
)
from experta.activation import Activation  # noqa: E402
from experta.conditionalelement import ConditionalElement  # noqa: E402
from experta.factlist import FactList  # noqa: E402
from experta.matchers.rete import ReteMatcher  # noqa: E402

# The Rete network's modules, for the host's fast paths (engine/inference/rete.py) only.
from experta.matchers.rete import abstract as rete_abstract  # noqa: E402
from experta.matchers.rete import check as rete_check  # noqa: E402
from experta.matchers.rete import mixins as rete_mixins  # noqa: E402
from experta.matchers.rete import nodes as rete_nodes  # noqa: E402
from experta.matchers.rete import token as rete_token  # noqa: E402
from experta.strategies import Strategy  # noqa: E402
from experta.utils import freeze, frozenlist  # noqa: E402
from frozendict import frozendict  # noqa: E402  (experta's own dependency)

# Undo experta's import-time logging.basicConfig().
for _handler in list(_root.handlers):
    if _handler not in _handlers_before:
        _root.removeHandler(_handler)

VERSION = getattr(experta, "__version__", "1.9.4")

__all__ = [
    "AND", "AS", "EXISTS", "FORALL", "L", "MATCH", "NOT", "OR", "P", "TEST", "W",
    "Activation", "ConditionalElement", "DefFacts", "Fact", "FactList", "Field", "KnowledgeEngine",
    "Rule", "Strategy",
    "ReteMatcher", "VERSION", "freeze", "frozendict", "frozenlist", "rete_abstract", "rete_check",
    "rete_mixins", "rete_nodes",
    "rete_token", "watchers",
]
