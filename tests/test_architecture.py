"""The package layout holds: the import contracts in pyproject.toml (layers, the web tier on
simulation.core only, no cycles), a web app that never loads MuJoCo, and set ids that hash the
science but not the research tooling."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from simulation.core.manifest import set_id_of
from simulation.core.paths import PACKAGE_DIR, REPO_DIR
from simulation.core.request import SetRequest
from simulation.pipeline import build as build_module
from simulation.pipeline.code_hash import code_files, code_sha256

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def test_the_import_contracts_are_kept():
    done = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=REPO_DIR, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def test_the_web_app_never_loads_mujoco(tmp_path):
    code = (
        "import sys\n"
        "from app.config import Settings\n"
        "from app.db import make_engine\n"
        "from app.main import create_app\n"
        "from app.migrate import upgrade\n"
        f"settings = Settings(database_url='sqlite:///{tmp_path}/db.sqlite', "
        f"media_dir='{tmp_path}')\n"
        "upgrade(make_engine(settings))\n"
        "create_app(settings)\n"
        "print(sorted(m for m in sys.modules if m == 'mujoco' or m.startswith('mujoco.')))\n"
        "print(sorted(m for m in sys.modules if m.startswith(('simulation.', 'research'))))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO_DIR, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    mujoco_line, science_line = done.stdout.strip().splitlines()[-2:]
    assert mujoco_line == "[]"
    loaded = eval(science_line)  # a printed list of module names
    assert all(m.startswith("simulation.core") for m in loaded), loaded


def _copy_tree(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the simulation package and the research package side by side."""
    ignore = shutil.ignore_patterns("__pycache__")
    sim = tmp_path / "simulation"
    shutil.copytree(PACKAGE_DIR, sim, ignore=ignore)
    research = tmp_path / "research"
    shutil.copytree(REPO_DIR / "research", research, ignore=ignore)
    return sim, research


def _set_id(sim: Path, monkeypatch) -> str:
    """The id of one fixed set request as the code in `sim` would give it."""
    monkeypatch.setattr(build_module, "code_sha256", lambda: code_sha256(sim))
    request = SetRequest(runner="male", noise="white", seed=2, levels=3, duration_s=2.0,
                         limit=0.3).validated()
    inputs = build_module.set_inputs(
        request, {"kind": "simulation", "runner": "male", "params_sha256": "p" * 64},
        build_module.noise_spec(request), {"rad_p2p": 0.3}, {"camera": {"view": "side"}})
    return set_id_of(inputs)


def test_set_ids_hash_the_science_and_not_the_tooling(tmp_path, monkeypatch):
    sim, research = _copy_tree(tmp_path)
    before = code_sha256(sim)
    set_id = _set_id(sim, monkeypatch)
    assert before == code_sha256(PACKAGE_DIR), "the copy hashes like the package"
    covered = {p.relative_to(sim).as_posix() for p in code_files(sim)}
    science = {"noise/signals.py", "runner/controller.py", "params/male.toml", "render.toml"}
    assert science <= covered
    assert not any(p.startswith("results/") for p in covered), "limits enter through the maximum"

    # Tooling: research modules, docs, tests and the measured limits leave the hash alone.
    tune = research / "tune.py"
    tune.write_text(tune.read_text() + "\n# a docs table changed\n")
    limits = sim / "results" / "limits.toml"
    limits.write_text(limits.read_text() + "\n# re-measured\n")
    assert code_sha256(sim) == before and _set_id(sim, monkeypatch) == set_id

    # The science: a noise module's text changes every set id.
    signals = sim / "noise" / "signals.py"
    signals.write_text(signals.read_text() + "\n# a changed signal\n")
    assert code_sha256(sim) != before and _set_id(sim, monkeypatch) != set_id
