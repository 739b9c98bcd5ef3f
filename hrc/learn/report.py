"""Write an evaluation report: Markdown and JSON always, PNG plots when matplotlib is installed.

matplotlib is optional (not a dependency of hrc): it is imported by name at
run time, so the report still has every number without it.
"""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

from hrc.learn.metrics import EvalReport, median


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else v


def report_dict(report: EvalReport) -> dict[str, Any]:
    """The whole report as JSON-ready data (NaN and inf become null)."""
    lat_by = {g: report.latencies(g) for g in report.classes}
    return {
        "format": "hrc.intent.eval/1",
        "model": report.model,
        "classes": list(report.classes),
        "n_sequences": report.n_sequences,
        "n_frames": report.n_frames,
        "frame_accuracy": report.frame_accuracy,
        "per_class_recall": {k: _num(v) for k, v in report.per_class_recall().items()},
        "confusion": [list(r) for r in report.confusion],
        "gestures": [
            asdict(e) | {"latency_s": e.latency_s, "detected": e.detected} for e in report.gestures
        ],
        "triggers": [asdict(t) for t in report.triggers],
        "rest_s": report.rest_s,
        "false_triggers": len(report.false_triggers()),
        "false_triggers_per_min": _num(report.false_triggers_per_min),
        "median_latency_s": _num(median(report.latencies())),
        "median_latency_s_by_gesture": {g: _num(median(v)) for g, v in lat_by.items() if v},
        "resets": report.resets,
        "decision": report.decision,
        "grace_s": report.grace_s,
        "goals": [asdict(g) | {"value": _num(g.value)} for g in report.goals],
        "history": None if report.history is None else json.loads(report.history.to_json()),
    }


def _ms(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.0f}"


def _decoder_text(dec: dict[str, Any]) -> str:
    if dec.get("decoder") == "gep":
        grammar = dec.get("grammar") or "the bundled gestures grammar"
        return f"GEP decoder ({grammar}) commit probability {dec['commit_prob']:g}"
    return f"decision policy threshold {dec['threshold']:g}"


def markdown(report: EvalReport, images: list[str]) -> str:
    cls = report.classes
    dec = report.decision
    lines = [
        f"# Intent model evaluation: `{Path(report.model).name}`",
        "",
        (
            f"{report.n_sequences} sequences, {report.n_frames} frames, "
            f"{report.rest_s / 60:.2f} min of `{dec['rest_class']}`; {_decoder_text(dec)}, "
            f"hold {dec['min_time_s']:g} s, "
            f"refractory {dec['refractory_s']:g} s, gap {dec['max_gap_s']:g} s"
            f" ({report.resets} resets)."
        ),
        "",
        "## Goals",
        "",
        "| goal | value | target | |",
        "|---|---|---|---|",
    ]
    for goal in report.goals:
        value = f"{goal.value:.4g}" if math.isfinite(goal.value) else "-"
        verdict = "pass" if goal.passed else "FAIL"
        lines.append(f"| {goal.name} | {value} | {goal.target} | {verdict} |")
    lines += [
        "",
        (
            f"Frame accuracy **{report.frame_accuracy:.2%}**; false triggers "
            f"**{len(report.false_triggers())}** ({report.false_triggers_per_min:.2f} per minute)."
        ),
        "",
        "## Confusion matrix (frames; rows: label, columns: prediction)",
        "",
        "| | " + " | ".join(cls) + " | recall |",
        "|---" * (len(cls) + 2) + "|",
    ]
    recall = report.per_class_recall()
    for c, row in zip(cls, report.confusion, strict=True):
        cells = " | ".join(str(v) for v in row)
        lines.append(f"| **{c}** | {cells} | {recall[c]:.2%} |")
    lines += [
        "",
        "## Detection latency from the labelled onset (ms)",
        "",
        "| gesture | count | detected | median | max |",
        "|---|---|---|---|---|",
    ]
    for g in cls:
        ev = [e for e in report.gestures if e.gesture == g]
        if not ev:
            continue
        lat = report.latencies(g)
        lines.append(
            f"| {g} | {len(ev)} | {sum(e.detected for e in ev)} | {_ms(median(lat))} | "
            f"{_ms(max(lat) if lat else None)} |"
        )
    missed = [e for e in report.gestures if not e.detected]
    if missed:
        lines += ["", "Not detected:", ""]
        lines += [
            f"- `{e.sequence}` {e.gesture} at {e.onset_s:.2f} s"
            + (f" (first trigger: {e.detected_as})" if e.detected_as else "")
            for e in missed
        ]
    odd = [t for t in report.triggers if t.kind in ("false", "wrong")]
    if odd:
        lines += ["", "False and wrong triggers:", ""]
        lines += [f"- `{t.sequence}` {t.kind} {t.gesture} at {t.t_s:.2f} s" for t in odd]
    h = report.history
    if h is not None:
        best = next(e for e in h.epochs if e.epoch == h.best_epoch)
        lines += [
            "",
            "## Training",
            "",
            (
                f"Layers {list(h.layers)}: {h.n_params_keras:,} parameters in Keras' count "
                f"({h.n_params_torch:,} in PyTorch's, two bias vectors per layer); "
                f"{len(h.epochs)} epochs{' (stopped early)' if h.stopped_early else ''}, "
                f"best epoch {h.best_epoch}: train loss {best.train_loss:.4f}, "
                f"validation loss {'-' if best.val_loss is None else f'{best.val_loss:.4f}'}."
            ),
            "",
            "| epoch | train loss | val loss | val accuracy |",
            "|---|---|---|---|",
        ]
        for e in h.epochs:
            vl = "-" if e.val_loss is None else f"{e.val_loss:.4f}"
            va = "-" if e.val_accuracy is None else f"{e.val_accuracy:.4f}"
            lines.append(f"| {e.epoch} | {e.train_loss:.4f} | {vl} | {va} |")
    if images:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in images]
    return "\n".join(lines) + "\n"


def _plots(report: EvalReport, out: Path) -> list[str]:
    """PNG files written (names relative to ``out``); none without matplotlib."""
    try:
        mpl = importlib.import_module("matplotlib")
    except ImportError:
        return []
    mpl.use("Agg")  # no display on a robot workstation or in CI
    plt: Any = importlib.import_module("matplotlib.pyplot")
    names: list[str] = []
    h = report.history
    if h is not None:
        fig, ax = plt.subplots(figsize=(6, 4))
        ep = [e.epoch for e in h.epochs]
        ax.plot(ep, [e.train_loss for e in h.epochs], label="train")
        val = [e.val_loss for e in h.epochs]
        if all(v is not None for v in val):
            ax.plot(ep, val, label="validation")
        ax.set(xlabel="epoch", ylabel="cross-entropy", title="Loss per epoch", yscale="log")
        ax.legend()
        fig.savefig(out / "loss.png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        names.append("loss.png")
    fig, ax = plt.subplots(figsize=(4.5, 4))
    ax.imshow(report.confusion, cmap="Blues")
    ax.set(xticks=range(len(report.classes)), yticks=range(len(report.classes)))
    ax.set_xticklabels(report.classes)
    ax.set_yticklabels(report.classes)
    ax.set(xlabel="predicted", ylabel="label", title="Confusion (frames)")
    for i, row in enumerate(report.confusion):
        for j, v in enumerate(row):
            ax.text(j, i, str(v), ha="center", va="center")
    fig.savefig(out / "confusion.png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    names.append("confusion.png")
    lat = {g: [v * 1e3 for v in report.latencies(g)] for g in report.classes}
    lat = {g: v for g, v in lat.items() if v}
    if lat:
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(list(lat.values()), label=list(lat), bins=20)
        ax.set(xlabel="ms after labelled onset", ylabel="gestures", title="Detection latency")
        ax.legend()
        fig.savefig(out / "latency.png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        names.append("latency.png")
    return names


def write_report(report: EvalReport, out_dir: str | Path) -> list[Path]:
    """``report.md``, ``report.json`` and the plots in ``out_dir`` (created); the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images = _plots(report, out)
    js = out / "report.json"
    js.write_text(json.dumps(report_dict(report), indent=2, allow_nan=False) + "\n", "utf-8")
    md = out / "report.md"
    md.write_text(markdown(report, images), encoding="utf-8")
    return [md, js, *(out / p for p in images)]


def comparison_rows(reports: dict[str, EvalReport]) -> list[dict[str, Any]]:
    """Per decoder: the trigger figures that differ between decoders (same frames)."""
    rows = []
    for name, r in reports.items():
        kinds = [t.kind for t in r.triggers]
        lat = r.latencies()
        rows.append(
            {
                "decoder": name,
                "gestures": len(r.gestures),
                "detected": sum(e.detected for e in r.gestures),
                "false_triggers": kinds.count("false"),
                "false_triggers_per_min": _num(r.false_triggers_per_min),
                "wrong": kinds.count("wrong"),
                "repeats": kinds.count("repeat"),
                "median_latency_s": _num(median(lat)),
                "max_latency_s": _num(max(lat)) if lat else None,
                "goals_passed": all(g.passed for g in r.goals),
            }
        )
    return rows


def write_comparison(reports: dict[str, EvalReport], out_dir: str | Path) -> list[Path]:
    """Each decoder's full report in ``out_dir/<decoder>/`` and, side by side,
    ``comparison.md`` and ``comparison.json`` in ``out_dir``; the paths."""
    out = Path(out_dir)
    files: list[Path] = []
    for name, r in reports.items():
        files += write_report(r, out / name)
    rows = comparison_rows(reports)
    js = out / "comparison.json"
    js.write_text(
        json.dumps({"format": "hrc.intent.compare/1", "decoders": rows}, indent=2, allow_nan=False)
        + "\n",
        "utf-8",
    )
    first = next(iter(reports.values()))
    lines = [
        f"# Decoders compared: `{Path(first.model).name}`",
        "",
        (
            f"{first.n_sequences} sequences, {first.n_frames} frames, "
            f"{first.rest_s / 60:.2f} min of rest; the same model outputs feed every decoder. "
            "A repeat is a second trigger inside one gesture (the daemon would be busy)."
        ),
        "",
        (
            "| decoder | detected | false triggers | wrong | repeats | median latency (ms) "
            "| max latency (ms) |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| [{row['decoder']}]({row['decoder']}/report.md) | {row['detected']}/"
            f"{row['gestures']} | {row['false_triggers']} | {row['wrong']} | {row['repeats']} | "
            f"{_ms(row['median_latency_s'])} | {_ms(row['max_latency_s'])} |"
        )
    md = out / "comparison.md"
    md.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [md, js, *files]
