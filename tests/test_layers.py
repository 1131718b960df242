"""The layer map of docs/ARCHITECTURE.md, checked on the package's imports (ast, nothing imported).

Fails when a lower layer imports a higher one, when one stage imports another stage, or on an import
cycle between modules. For layers, imports inside functions count too (the same dependency, only
later); cycles are between module-level imports (those break when the other module is imported first).
Imports guarded by ``if TYPE_CHECKING:`` (annotations only) never count.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "stereotrack"

BOTTOM, STAGE, PIPELINE, TOP = 0, 1, 2, 3
STAGES = ("sources", "depth", "detect", "track", "refine", "sinks")
# Modules of the package root and their layer; a new top-level module must be placed here (and in the map).
ROOT_LAYERS = {
    "__init__": BOTTOM,
    "camera": BOTTOM,
    "frame": BOTTOM,
    "config": BOTTOM,
    "geometry": BOTTOM,
    "ros_codec": BOTTOM,
    "summaries": BOTTOM,
    "registry": BOTTOM,
    "prompt": BOTTOM,
    "safe_io": BOTTOM,
    "hub": BOTTOM,
    "formats": BOTTOM,
    "box3d": BOTTOM,
    "box_fusion": BOTTOM,
    "grasp": BOTTOM,
    "track3d": BOTTOM,
    "scene_flow": BOTTOM,
    "motion_gate": BOTTOM,
    "objects3d": PIPELINE,
    "pipeline": PIPELINE,
    "pipeline_overlap": PIPELINE,
    "capture": PIPELINE,
    "pipeline_config": PIPELINE,
    "cli": TOP,
    "cli_eval": TOP,
    "cli_run": TOP,
    "cli_flags": TOP,
    "demo": TOP,
    "ros2_node": TOP,
}
BOTTOM_IN_PACKAGES = {"eval.metrics"}
"""Pure metric functions that live beside the eval tools but import nothing of the package above."""
TOP_PACKAGES = {"eval", "sweep"}


def layer_of(module: str) -> tuple[int, str]:
    """(layer, group) of ``stereotrack.X...``: group is the stage name for stages, else the layer name."""
    rel = module.removeprefix("stereotrack").lstrip(".")
    head = rel.split(".", 1)[0] if rel else "__init__"
    if rel in BOTTOM_IN_PACKAGES:
        return BOTTOM, "bottom"
    if head in STAGES:
        return STAGE, head
    if head in TOP_PACKAGES:
        return TOP, "top"
    if head not in ROOT_LAYERS:
        raise KeyError(
            f"stereotrack.{head} has no layer: add it to ROOT_LAYERS in tests/test_layers.py and to "
            "docs/ARCHITECTURE.md's layer map"
        )
    layer = ROOT_LAYERS[head]
    return layer, ("bottom", "stage", "pipeline", "top")[layer]


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def imports_of(path: Path, module: str, is_package: bool, toplevel: bool = False) -> set[str]:
    """Package modules imported by one file (relative resolved; TYPE_CHECKING-only skipped).

    ``toplevel``: only the imports that run when the module is imported (not those inside functions).
    """
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_lines(tree)
    base = module if is_package else module.rpartition(".")[0]
    out: set[str] = set()
    nodes = _toplevel_nodes(tree) if toplevel else ast.walk(tree)
    for node in nodes:
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "stereotrack")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parent = base.split(".")
                parent = parent[: len(parent) - node.level + 1]
                name = ".".join([*parent, node.module] if node.module else parent)
            else:
                name = node.module or ""
            if name.split(".")[0] != "stereotrack":
                continue
            out.add(name)
            for alias in node.names:  # ``from stereotrack.sources import recording`` imports a module
                out.add(f"{name}.{alias.name}")
    return out


def _toplevel_nodes(tree: ast.Module) -> list[ast.AST]:
    """Statements that run at import: the module body, into if/try/with blocks but not functions/classes."""
    out: list[ast.AST] = []
    todo: list[ast.AST] = list(tree.body)
    while todo:
        node = todo.pop()
        out.append(node)
        if isinstance(node, (ast.If, ast.Try, ast.With)):
            for name in ("body", "orelse", "finalbody", "handlers"):
                todo.extend(getattr(node, name, []))
        elif isinstance(node, ast.ExceptHandler):
            todo.extend(node.body)
    return out


def import_graph(root: Path = PACKAGE, toplevel: bool = False) -> dict[str, set[str]]:
    files = {_module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        targets = imports_of(path, mod, path.name == "__init__.py", toplevel)
        graph[mod] = {t for t in targets if t in files and t != mod}
    return graph


def violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for mod, targets in sorted(graph.items()):
        src_layer, src_group = layer_of(mod)
        for tgt in sorted(targets):
            tgt_layer, tgt_group = layer_of(tgt)
            if tgt_layer > src_layer:
                out.append(f"{mod} (layer {src_group}) imports higher {tgt} (layer {tgt_group})")
            elif src_layer == tgt_layer == STAGE and src_group != tgt_group:
                out.append(f"stage {mod} imports another stage's {tgt}")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import cycles between modules (a package and its own submodules excepted: __init__ re-exports)."""

    def edges(mod: str) -> set[str]:
        return {t for t in graph.get(mod, ()) if not t.startswith(mod + ".")}

    found: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(mod: str) -> None:
        state[mod] = 1
        stack.append(mod)
        for t in sorted(edges(mod)):
            if state.get(t) == 1:
                cyc = stack[stack.index(t) :]
                if not any(m.startswith(c + ".") for c in cyc for m in cyc):  # package <-> own child
                    found.append([*cyc, t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[mod] = 2

    for mod in sorted(graph):
        if mod not in state:
            visit(mod)
    return found


def test_every_module_has_a_layer() -> None:
    for mod in import_graph():
        layer_of(mod)


def test_no_layer_or_stage_violation() -> None:
    assert violations(import_graph()) == []


def test_no_import_cycle() -> None:
    assert cycles(import_graph(toplevel=True)) == []


@pytest.mark.parametrize(
    ("planted", "expect"),
    [
        ("camera.py", "stereotrack.camera (layer bottom) imports higher stereotrack.pipeline"),
        ("depth/base.py", "stage stereotrack.depth.base imports another stage's stereotrack.track.base"),
    ],
)
def test_a_planted_violation_fails(tmp_path: Path, planted: str, expect: str) -> None:
    import shutil

    root = tmp_path / "stereotrack"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    target = {"camera.py": "stereotrack.pipeline", "depth/base.py": "stereotrack.track.base"}[planted]
    with (root / planted).open("a") as f:
        f.write(f"\n\ndef _planted() -> None:\n    import {target}  # noqa\n")
    assert expect in "\n".join(violations(import_graph(root)))


def test_a_planted_cycle_fails(tmp_path: Path) -> None:
    import shutil

    root = tmp_path / "stereotrack"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    with (root / "geometry.py").open("a") as f:
        f.write("\nfrom stereotrack.prompt import Prompt  # noqa\n")
    with (root / "prompt.py").open("a") as f:
        f.write("\nfrom stereotrack.geometry import mask_indices  # noqa\n")
    found = cycles(import_graph(root, toplevel=True))
    assert any({"stereotrack.geometry", "stereotrack.prompt"} <= set(c) for c in found), found


def test_fiducial_scenes_import_first() -> None:
    """The cycle this test found: importing aruco_scene before scenes failed (a half-initialised module)."""
    import subprocess
    import sys

    code = "import stereotrack.sources.synthetic.aruco_scene as a; assert 'aruco' in a.SCENARIOS"
    subprocess.run([sys.executable, "-c", code], check=True)
