"""The documentation: the site builds with `mkdocs build --strict` (a broken link,
reference or generated page fails it), and every Python code block of the README and
the guides runs as written, top to bottom, each file in one namespace."""

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("docs")  # one worker: the pages' examples share compiled programs

ROOT = Path(__file__).resolve().parent.parent
#: The pages whose code blocks a newcomer runs (the lab notes are history, not a guide).
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs" / "guide").glob("*.md"))]
PAGES = [p for p in PAGES if p.name != "lab-notes.md"]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(path: Path) -> list[str]:
    return BLOCK.findall(path.read_text())


def test_the_guides_have_code_to_run():
    with_code = [p.name for p in PAGES if python_blocks(p)]
    assert {"README.md", "getting-started.md", "model-interface.md", "compilation.md"} <= set(with_code)


@pytest.mark.parametrize("path", [p for p in PAGES if python_blocks(p)], ids=lambda p: p.name)
def test_code_blocks_run(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": f"docs_{path.stem}"}
    for i, block in enumerate(python_blocks(path)):
        try:
            exec(compile(block, f"{path.name}[block {i + 1}]", "exec"), namespace)
        except Exception as error:  # name the block that failed
            raise AssertionError(f"{path.name}, code block {i + 1} failed: {error!r}\n{block}") from error


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")
def test_the_site_builds_strictly(tmp_path):
    from mkdocs.commands.build import build
    from mkdocs.config import load_config

    config = load_config(str(ROOT / "mkdocs.yml"), site_dir=str(tmp_path / "site"), strict=True)
    build(config)  # raises mkdocs.exceptions.Abort on any warning
    site = tmp_path / "site"
    reference = (site / "config-reference" / "index.html").read_text()
    for key in ("position_sigma_mm", "tension_sigma_N", "chunk_trials", "tau_mNm", "force_mN", "target_force_sigma_mN"):
        assert key in reference, key
    assert "contforce sweep" in (site / "cli" / "index.html").read_text()
    example = (site / "examples" / "01_reproducing_the_paper" / "index.html").read_text()
    assert "data:image/png;base64" in example  # the notebook's figures, committed with it
    api = (site / "api" / "models" / "index.html").read_text()
    assert "PlanarTendonRobot" in api and "tendon_terminations" in api
