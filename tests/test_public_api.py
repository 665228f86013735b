"""The public surface: every exported name resolves, and the README's example runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import manitrack

README = Path(__file__).resolve().parents[1] / "README.md"


def test_every_name_in___all___resolves():
    missing = [name for name in manitrack.__all__ if not hasattr(manitrack, name)]
    assert missing == []
    assert len(set(manitrack.__all__)) == len(manitrack.__all__)


def test_import_loads_each_name_on_first_use():
    """``import manitrack`` loads numpy only; a name brings its module (Experiment: Pinocchio);
    ``simulate`` stays the function after its module is imported, and subpackages resolve."""
    code = ("import sys, manitrack\nheavy = ('pinocchio', 'mujoco', 'scipy', 'matplotlib')\n"
            "print([m for m in heavy if m in sys.modules])\nmanitrack.Experiment\n"
            "import manitrack.simulate\nprint([m for m in heavy[:1] if m in sys.modules], "
            "callable(manitrack.simulate), manitrack.geometry.se3.SE3 is manitrack.SE3)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.split("\n")[:2] == ["[]", "['pinocchio'] True True"], out


def test_readme_python_example_runs(tmp_path, monkeypatch):
    text = README.read_text()
    block = re.search(r"## Python API\n\n```python\n(.*?)```", text, re.S)
    assert block, "README has no Python API example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    assert (tmp_path / "panda-apd.npz").is_file()
    assert namespace["rollout"].meta["controller"] == "augmented-pd"


def test_ci_runs_the_readme_test_command_verbatim():
    """The README opens with exactly two set-up commands; .ci/run runs the second verbatim."""
    commands = re.findall(r"```bash\n(.*?)\n```", README.read_text(), re.S)
    assert len(commands) >= 2
    main_job, tests = commands[0], commands[1]
    assert "manitrack compare" in main_job and "pytest" in tests
    ci = (README.parent / ".ci" / "run").read_text().splitlines()
    assert tests in ci


def test_every_relative_link_and_image_in_the_docs_resolves():
    """README.md, CHANGELOG.md and docs/*.md: every relative link or image names a file that
    exists, and a '#fragment' into a Markdown page names one of its headings."""

    def anchors(page: Path) -> set[str]:
        heads = re.findall(r"^#+ (.*)$", page.read_text(), re.M)
        return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}

    root = README.parent
    pages = [README, root / "CHANGELOG.md", *sorted((root / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # code is not a link
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue  # https:, mailto:
            path, _, fragment = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.name}: {target}")
            elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
                broken.append(f"{page.name}: {target} (no such heading)")
    assert broken == []


def test_arrays_and_geometry_import_nothing_above_them():
    """arrays.py is the lowest layer (numpy and manitrack.errors); geometry/ adds only itself."""
    import ast

    src = README.parent / "src" / "manitrack"
    allowed = {"arrays.py": {"manitrack.errors"}}
    files = {"arrays.py": src / "arrays.py", **{f"geometry/{p.name}": p
                                                for p in (src / "geometry").glob("*.py")}}
    for name, path in files.items():
        ok = allowed.get(name, {"manitrack.errors", "manitrack.arrays"})
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("manitrack"):
                assert node.module in ok or node.module.startswith("manitrack.geometry"), (
                    f"{name} imports {node.module}")


def test_the_package_and_pyproject_state_one_version_and_the_changelog_has_it():
    import tomllib

    root = README.parent
    version = tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    assert manitrack.__version__ == version
    assert f"\n## {version}\n" in (root / "CHANGELOG.md").read_text()
