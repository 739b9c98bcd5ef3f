"""The package is layered like python-can: nothing imports upward, no cycles,
onnxruntime never on the human side, torch only in the training code."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "hrc"

# Lower number = lower layer. The longest matching prefix decides.
LAYERS: dict[str, int] = {
    "hrc": 0,
    "hrc.errors": 0,
    "hrc.fingers": 0,
    "hrc.wire": 1,
    "hrc.capture": 1,
    "hrc.glove.message": 1,
    "hrc.glove.framer": 1,
    "hrc.glove.link_model": 1,
    "hrc.glove.scoring": 1,
    "hrc.glove.rfind_baseline": 1,
    "hrc.glove.config": 1,
    "hrc.glove.script": 1,
    "hrc.glove": 2,
    "hrc.settings": 1,
    "hrc.mocap": 2,
    "hrc.mocap.sample": 1,
    "hrc.mocap.record": 1,
    "hrc.mocap.table": 1,
    "hrc.mocap.occlusion": 1,
    "hrc.mocap.config": 1,
    "hrc.bench": 3,
    "hrc.demo_human": 3,
    "hrc.demo": 3,
    "hrc.models": 1,
    "hrc.gep": 1,
    "hrc.robot.intent.trust": 1,
    "hrc.grammars": 1,
    "hrc.human": 3,
    "hrc.robot": 3,
    "hrc.train": 3,
    "hrc.xarm": 2,
    "hrc.faults": 2,
    "hrc.faults.system": 3,
    "hrc.xarm.wire": 1,
    "hrc.xarm.controller": 1,
    "hrc.xarm.record": 1,
    "hrc.demos": 3,
    "hrc.demos.format": 1,
    "hrc.demos.actions": 1,
    "hrc.plan": 3,
    "hrc.learn": 3,
    "hrc.ops": 3,
    "hrc.taps": 2,
    "hrc.taps.config": 1,
    "hrc.taps.records": 1,
    "hrc.dashboard": 3,
    "hrc.dashboard.hub": 1,
    "hrc.dashboard.config": 1,
    "hrc.human.sensor_record": 1,
    "hrc.security": 1,
    "hrc.cli": 4,
}
HUMAN_SIDE = (
    "hrc.mocap",
    "hrc.settings",
    "hrc.wire",
    "hrc.capture",
    "hrc.glove",
    "hrc.human",
    "hrc.cli.human",
    "hrc.demo_human",
)


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(mod: str) -> int:
    best = max((p for p in LAYERS if mod == p or mod.startswith(p + ".")), key=len)
    return LAYERS[best]


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


MODULES = {module_name(p): imports(p) for p in sorted(ROOT.rglob("*.py"))}


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_no_upward_imports(mod: str) -> None:
    for imp in MODULES[mod]:
        if imp == "hrc" or imp.startswith("hrc."):
            assert layer(imp) <= layer(mod), (
                f"{mod} (layer {layer(mod)}) imports {imp} (layer {layer(imp)})"
            )


def test_no_import_cycles() -> None:
    graph = {m: {i for i in deps if i in MODULES and i != m} for m, deps in MODULES.items()}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for n in graph[m]:
            if state.get(n) == 1:
                pytest.fail("import cycle: " + " -> ".join([*stack, m, n]))
            if n not in state:
                visit(n, [*stack, m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


def test_onnxruntime_never_on_the_human_side() -> None:
    for mod, deps in MODULES.items():
        if mod.startswith(HUMAN_SIDE):
            assert not any(d.split(".")[0] == "onnxruntime" for d in deps), mod


def test_torch_only_in_training_code() -> None:
    # The inference benchmark compares against PyTorch eager when it is installed.
    for mod, deps in MODULES.items():
        if any(d.split(".")[0] == "torch" for d in deps):
            assert mod.startswith("hrc.train") or mod == "hrc.bench.inference", mod
