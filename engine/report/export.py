"""A run's answer for a user's program: the selected candidate's parameters by name.

``teacher best RUN`` writes :func:`best_parameters` as JSON (or YAML) so that the
program being tuned can load it: one mapping name -> value, values as the
algorithm sees them (int for integer parameters, the choice's name for a
categorical one); an algorithm with several channels (the edgel matcher) has a
``channels`` list of one mapping per channel, coarsest first.
"""

from __future__ import annotations

import json

from knowledge_base.errors import UsageError
from knowledge_base.store import Store


def best_parameters(store: Store, run: int) -> dict:
    """name -> value of ``run``'s selected candidate; UsageError if there is none."""
    from engine.report.summary import space_of

    rec = store.run(run)
    if not rec.selected:
        raise UsageError(f"run {run} has no selected candidate ({rec.status}); "
                         f"finish it with `teacher tune --resume {run}`")
    space = space_of(rec)
    if space is None:
        raise UsageError(f"run {run} does not record its parameter space; "
                         "its candidate strings are in `teacher show --json`")
    return space.by_name(space.parse(store.candidate(run, rec.selected).text))


def to_yaml(value, indent: int = 0) -> str:
    """YAML of a mapping of scalars and lists of mappings (what best_parameters gives)."""
    pad = " " * indent
    lines = []
    for key, v in value.items():
        if isinstance(v, list):
            lines.append(f"{pad}{key}:")
            for item in v:
                body = to_yaml(item, indent + 4).splitlines()
                lines.append(f"{pad}  - {body[0].strip()}")
                lines.extend(f"{pad}    {b.strip()}" for b in body[1:])
        else:
            lines.append(f"{pad}{key}: {_scalar(v)}")
    return "\n".join(lines) + "\n"


def _scalar(v) -> str:
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return repr(v)
    return json.dumps(str(v))  # a quoted string is valid YAML
