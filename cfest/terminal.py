"""What the commands print, on a terminal and off it.

On a terminal, a rich table fits the window: its cells wrap. Piped into a
file, `grep` or a CI log, a wrapped row is two lines and a cut name is lost,
so `print_table` prints it there at its natural width, one row a line.
`say` prints a line of plain text the same way, and never as markup: rich
would take ``[s]`` in a path for strike-through and drop it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

_WIDEST = 10_000  # characters: no table of cfest's is wider


def print_table(console: Console, table: Table) -> None:
    """Print `table`: fitted to a terminal, at its natural width anywhere else."""
    from rich.measure import Measurement

    if console.is_terminal:
        console.print(table)
        return
    natural = Measurement.get(console, console.options.update_width(_WIDEST), table).maximum
    width = console.width
    console.width = max(width, natural)  # `print(width=...)` would cap it at the console's
    try:
        console.print(table)
    finally:
        console.width = width


def say(console: Console, text: str) -> None:
    """Print `text` as it is: no markup, no highlighting, no wrapping but the terminal's."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)
