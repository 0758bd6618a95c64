"""Benchmark output that regenerates the documentation's benchmarks page: a script run
with `--write-docs` also writes its table, dated and with the command that made it, to
`docs/benchmarks/NAME.md`, which `docs/benchmarks.md` includes."""

import datetime
import os
import platform
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs" / "benchmarks"


class Report:
    """Collects the lines a benchmark prints (`report.line(text)` prints and keeps
    them), then `report.write(name, title)` if `--write-docs` was given."""

    def __init__(self, write: bool):
        self.write_docs = write
        self.lines = []

    def line(self, text: str = "") -> None:
        print(text, flush=True)
        self.lines.append(text)

    def write(self, name: str, title: str) -> None:
        if not self.write_docs:
            return
        import jax

        command = "python " + " ".join(["benchmarks/" + Path(sys.argv[0]).name, *sys.argv[1:]])
        host = f"{platform.machine()}, {os.cpu_count()} CPU cores, {jax.devices()[0].platform}, jax {jax.__version__}"
        text = (f"### {title}\n\n{datetime.date.today().isoformat()}, `{command.replace(' --write-docs', '')}` "
                f"({host}):\n\n" + "\n".join(self.lines) + "\n")
        DOCS.mkdir(exist_ok=True)
        (DOCS / f"{name}.md").write_text(text)
        print(f"wrote {DOCS / (name + '.md')}")
