"""Tables of candidates that fit the terminal they are printed on.

A candidate's row holds numbers (tests, score, interval, ...) and one long
string, its parameters.  Nothing is ever cut: when the table with the
parameters in a column fits the width it is printed as a rich table; when it
does not, the layout changes to a stacked one, where the numbers stay in
aligned columns and each candidate's parameters go on a line of their own
beneath its row (broken at channel boundaries when even that line is too
long).  Optional columns (``Col.drop`` > 0) are left out of the stacked
layout, highest first, until the numbers fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rich.console import Group
from rich.table import Table
from rich.text import Text

# Columns are separated by two spaces in the stacked layout.
GAP = 2
INDENT = 4


@dataclass(frozen=True)
class Col:
    """A column: its header, alignment and how readily it is left out (0 = never)."""

    name: str
    right: bool = True
    drop: int = 0
    # Left out of the stacked layout, its value joins the parameter line instead.
    tag: bool = False


def _box_width(widths: Sequence[int]) -> int:
    # rich's box: one space of padding either side of each cell, one rule between
    # and around the columns.
    return sum(widths) + 3 * len(widths) + 1


def candidate_table(title: str, cols: Sequence[Col], rows: Sequence[Sequence[str]],
                    params: Sequence[str], *, width: int, params_header: str = "parameters",
                    styles: Sequence[str | None] | None = None, caption: str | None = None,
                    plain: bool = False, params_after: int = 1):
    """A renderable of ``rows`` (cells as strings, one per ``cols``) with ``params``.

    The parameters column comes after the first ``params_after`` columns (the
    candidate id) in the wide layout.  ``plain`` lays it out as aligned text without a box (the
    live view's: a rich Table costs milliseconds a frame to measure).
    """
    styles = list(styles or [None] * len(rows))
    k = params_after
    all_cols = [*cols[:k], Col(params_header, right=False), *cols[k:]]
    cells = [[*r[:k], p, *r[k:]] for r, p in zip(rows, params)]
    widths = [max([len(c.name)] + [len(r[k]) for r in cells]) for k, c in enumerate(all_cols)]
    if _box_width(widths) <= width and not plain:
        table = Table(title=title, caption=caption)
        for c in all_cols:
            table.add_column(c.name, justify="right" if c.right else "left", no_wrap=True)
        for r, st in zip(cells, styles):
            table.add_row(*r, style=st)
        return table
    if plain and sum(widths) + GAP * (len(widths) - 1) <= width:
        return _aligned(title, all_cols, cells, styles)
    return _stacked(title, cols, rows, params, width=width, styles=styles, caption=caption)


def _line(cols, widths, cells) -> str:
    return (" " * GAP).join(c.rjust(w) if col.right else c.ljust(w)
                            for col, w, c in zip(cols, widths, cells)).rstrip()


def _aligned(title, cols, cells, styles):
    widths = [max([len(c.name)] + [len(r[k]) for r in cells]) for k, c in enumerate(cols)]
    text = Text(no_wrap=True, overflow="fold")
    text.append(title + "\n", style="bold")
    text.append(_line(cols, widths, [c.name for c in cols]), style="underline")
    for r, st in zip(cells, styles):
        text.append("\n" + _line(cols, widths, r), style=st or "")
    return text


def _stacked(title, cols, rows, params, *, width, styles, caption):
    keep = list(range(len(cols)))

    def widths_of(ks):
        return [max([len(cols[k].name)] + [len(r[k]) for r in rows]) for k in ks]

    def total(ks):
        w = widths_of(ks)
        return sum(w) + GAP * (len(w) - 1)

    for level in sorted({c.drop for c in cols if c.drop > 0}, reverse=True):
        if total(keep) <= width:
            break
        keep = [k for k in keep if cols[k].drop != level]
    w = widths_of(keep)

    def line(cells):
        out = []
        for k, c, wk in zip(keep, cells, w):
            out.append(c.rjust(wk) if cols[k].right else c.ljust(wk))
        return (" " * GAP).join(out).rstrip()

    text = Text(no_wrap=True, overflow="fold")
    text.append(title + "\n", style="bold")
    text.append(line([cols[k].name for k in keep]), style="underline")
    tagged = [k for k in range(len(cols)) if k not in keep and cols[k].tag]
    for r, p, st in zip(rows, params, styles):
        text.append("\n" + line([r[k] for k in keep]), style=st or "")
        p = " ".join([p, *(f"({r[k]})" for k in tagged if r[k])])
        for piece in wrap_params(p, width - INDENT):
            text.append("\n" + " " * INDENT + piece, style=st or "")
    notes = []
    if caption:
        notes.append(Text(caption, style="italic"))
    left_out = [cols[k].name for k in range(len(cols)) if k not in keep and not cols[k].tag]
    if left_out:
        notes.append(Text(f"(left out at this width: {', '.join(left_out)}; "
                          "`--json` or a wider terminal shows them)", style="dim"))
    return Group(text, *notes)


def wrap_params(text: str, width: int) -> list[str]:
    """``text`` in lines of at most ``width``, broken after a channel's ``/`` or at a
    space; a piece with neither is folded (the only case a value is split)."""
    width = max(width, 8)
    if len(text) <= width:
        return [text]
    pieces: list[str] = []
    current = ""
    for token in _tokens(text):
        if current and len(current) + len(token) > width:
            pieces.append(current.rstrip())
            current = token.lstrip()
        else:
            current += token
        while len(current) > width:
            pieces.append(current[:width])
            current = current[width:]
    if current.strip():
        pieces.append(current.rstrip())
    return pieces


def _tokens(text: str) -> list[str]:
    """Pieces ending at a break point: after '/' or before a space."""
    out, cur = [], ""
    for ch in text:
        if ch == " " and cur:
            out.append(cur)
            cur = ""
        cur += ch
        if ch == "/":
            out.append(cur)
            cur = ""
    if cur:
        out.append(cur)
    return out
