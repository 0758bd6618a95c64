"""The built-in filter entries, one module per filter."""

from . import adaptive, iterated, paper, recursive, unscented, window
from ._entry import FilterEntry as FilterEntry

#: The entries, in the order configs list them.
ENTRIES = {m.ENTRY.name: m.ENTRY for m in (paper, recursive, iterated, unscented, window, adaptive)}
