"""The design's import direction, checked on the source: rooms only import downwards."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "uwloc"
# top-level leaves every room may use; they import no room (uwloc.seeds: the map seed
# ranges, which uwloc.rl guards its configs with and uwloc.sim.maps reads names with;
# uwloc.bitgen: generators drawn in compiled code, by the filter's kernels and the world's;
# uwloc.progress: the progress bars of long work, readable in logs)
SHARED = {"uwloc.errors", "uwloc.config", "uwloc.cache", "uwloc.atomic", "uwloc.stats",
          "uwloc.seeds", "uwloc.bitgen", "uwloc.progress"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _room_files(room: str) -> list[Path]:
    return sorted((PKG / room).rglob("*.py"))


@pytest.mark.parametrize(
    ("room", "forbidden"),
    [
        ("estimation", ("uwloc.sim", "uwloc.planners", "uwloc.rl", "uwloc.record", "uwloc.eval",
                        "mujoco", "torch", "trimesh", "gymnasium", "rerun")),
        ("rl", ("uwloc.sim", "uwloc.estimation", "uwloc.planners", "uwloc.record",
                "uwloc.eval", "mujoco", "gymnasium", "rerun", "trimesh")),
        ("sim", ("uwloc.planners", "uwloc.rl", "uwloc.record", "uwloc.eval", "torch", "rerun")),
        ("planners", ("uwloc.record", "uwloc.eval")),
    ],
)
def test_rooms_import_only_downwards(room, forbidden):
    for path in _room_files(room):
        for name in _imports(path):
            assert not name.startswith(forbidden), f"{path.relative_to(PKG)} imports {name}"


def test_only_the_env_wiring_in_sim_touches_estimation():
    allowed = {"env.py", "assembly.py"}
    for path in _room_files("sim"):
        if path.name in allowed:
            continue
        for name in _imports(path):
            assert not name.startswith("uwloc.estimation"), f"sim/{path.name} imports {name}"


def test_torch_lives_only_in_rl_and_its_adapter():
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        if rel.startswith("rl/") or rel in {"planners/rl_policy.py"}:
            continue
        for name in _imports(path):
            assert not name.startswith("torch"), f"{rel} imports {name}"


@pytest.mark.parametrize("module", sorted(SHARED))
def test_shared_leaves_import_no_room(module):
    path = PKG / f"{module.removeprefix('uwloc.')}.py"
    for name in _imports(path):
        assert not name.startswith("uwloc.") or name in SHARED, f"{module} imports {name}"
