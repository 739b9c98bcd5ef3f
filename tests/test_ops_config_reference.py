"""docs/configuration-robot.md is generated from the RobotConfig dataclasses and stays so."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hrc.ops.config_reference import (
    ROBOT_DOCS,
    attribute_docs,
    main,
    reference_markdown,
    robot_reference,
    undocumented,
)
from hrc.robot.config import RobotConfig

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration-robot.md"


def test_reference_doc_is_in_sync() -> None:
    assert DOC.read_text(encoding="utf-8") == robot_reference(), (
        "docs/configuration-robot.md is stale: run"
        " `python -m hrc.ops.config_reference --robot > docs/configuration-robot.md`"
    )


def test_every_robot_key_is_documented() -> None:
    assert undocumented(RobotConfig, ROBOT_DOCS) == []
    assert "(undocumented)" not in robot_reference()


def test_main_prints_the_reference() -> None:
    out: list[str] = []
    assert main(["--robot"], out.append) == 0
    assert out == [robot_reference()]


@dataclass(frozen=True)
class _Inner:
    #: how far, in a
    #: comment of two lines
    distance_mm: float = 1.0
    # an ordinary comment is no documentation
    other: int = 0
    tagged: str = field(default="x", metadata={"doc": "from metadata", "unit": "widgets"})


@dataclass(frozen=True)
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    #: a top-level key
    name: str = ""


def test_docs_come_from_metadata_comments_and_the_table() -> None:
    assert attribute_docs(_Inner) == {"distance_mm": "how far, in a comment of two lines"}
    text = reference_markdown(
        _Outer,
        title="T",
        intro=["intro"],
        sections={"inner": "Inner things."},
        table={(_Inner, "other"): ("", "from the | table")},
    )
    assert text.startswith("# T\n\nintro\n")
    assert '| `name` | string | — | `""` | a top-level key |' in text
    assert "| `distance_mm` | number | mm | `1.0` | how far, in a comment of two lines |" in text
    assert "| `other` | integer | — | `0` | from the \\| table |" in text
    assert '| `tagged` | string | widgets | `"x"` | from metadata |' in text
    assert text.index("## Top level") < text.index("## `[inner]`")
    assert undocumented(_Outer, {}) == ["inner.other"]
