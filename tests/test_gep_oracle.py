"""GEP conformance against the reference implementations' recorded outputs.

Every JSON file of tests/data/gep-oracle/ (a copy of shared/gep-oracle/, which
is compared too when present): best sentence, log probabilities to 1e-9, frame
labels, parsing/prefix probabilities of every cached prefix, Stolcke prefix
probabilities, and the online steps.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hrc.gep import OnlineParser, parse, parse_grammar, prefix_log_probs
from hrc.gep.earley import grammar_prefix_log_prob
from hrc.gep.grammar import Grammar

DATA = Path(__file__).parent / "data" / "gep-oracle"
FILES = sorted(p.name for p in DATA.glob("*.json"))
TOL = 1e-9
LOG0 = -1.7976931348623157e308  # the references' log 0


def _load(name: str) -> dict[str, Any]:
    return json.loads((DATA / name).read_text(encoding="utf-8"))


def _setup(d: dict[str, Any]) -> tuple[Grammar, np.ndarray, dict[str, int]]:
    inp = d["input"]
    index: dict[str, int] = inp.get("symbols_index") or inp["symbols_index (passed as mapping=)"]
    classes = sorted(index, key=index.__getitem__)
    g = parse_grammar("\n".join(inp["rules_as_written"]), classes=classes)
    return g, np.asarray(inp["classifier_output_frames_by_classes"]), index


def _prefix(text: str, index: dict[str, int]) -> list[int]:
    if text == "<eps>":
        return []
    # the ICML files write class indices, the PAMI file the grammar's symbols
    return [index[s] if s in index else int(s) for s in text.split()]


def _close_log(ours: float, theirs: float) -> bool:
    if theirs <= LOG0 / 2:
        return ours == -math.inf
    return abs(ours - theirs) <= TOL


def _check_cache(g: Grammar, y: np.ndarray, index: dict[str, int],
                 cache: dict[str, Any], prior: bool) -> int:
    n = 0
    for key, v in cache.items():
        col, pre = prefix_log_probs(g, y, _prefix(key, index), prior=prior)
        ref = v["log_parsing_prob_t"]
        assert all(_close_log(a, b) for a, b in zip(col.tolist(), ref, strict=True)), key
        ref_pre = v["log_prefix_prob_T"]
        assert _close_log(pre, ref_pre), (key, pre, ref_pre)
        n += 1
    return n


def test_every_oracle_file_is_covered() -> None:
    assert sorted([
        "bruteforce_crosscheck.json",
        "icml_original_parsing_example.json",
        *[f"icml_original_parsing_example_first{i}frames.json" for i in range(1, 5)],
        "pami_test_parsing_example.json",
    ]) == FILES


@pytest.mark.parametrize("name", [f for f in FILES if f.startswith("icml")])
def test_icml_files(name: str) -> None:
    d = _load(name)
    g, y, index = _setup(d)
    out = d["output"]
    # the reference lets any prefix end (that is how "0 +" wins on 3 frames)
    r = parse(g, y, prior=False, complete_only=False)
    assert " ".join(str(k) for k in r.classes) == out["best_string"]
    assert list(r.sentence) == out["best_string_symbols"]
    assert abs(r.log_prob - out["log_prob"]) <= TOL
    assert list(r.labels) == out["compute_labels"]["frame_labels"]
    assert list(r.segment_ends) == out["compute_labels"]["segment_end_frames"]
    assert r.exact
    assert _check_cache(g, y, index, out["cached_prob"], prior=False) == len(out["cached_prob"])


def test_icml_offline_needs_a_complete_sentence() -> None:
    d = _load("icml_original_parsing_example_first3frames.json")
    g, y, _ = _setup(d)
    r = parse(g, y, complete_only=True)
    # "0 +" is not a sentence; the best whole sentence on 3 frames is "0"
    assert r.sentence == ("0",)
    assert abs(r.log_prob - math.log(0.8 * 0.8 * 0.1)) <= TOL
    assert r.labels == (0, 0, 0)


@pytest.mark.parametrize(("key", "prior"), [("classic_GEP", False), ("adj_prior_False", False),
                                           ("adj_prior_True", True)])
def test_pami_offline(key: str, prior: bool) -> None:
    d = _load("pami_test_parsing_example.json")
    g, y, index = _setup(d)
    out = d["output"][key]
    r = parse(g, y, prior=prior, complete_only=False)
    assert " ".join(r.sentence) == out["best_string"]
    assert abs(r.log_prob - out["returned_value"]) <= TOL
    # the references cannot label "+" (int("+")); ours: 0 0 + + + 1 1 1 1
    assert r.labels == (0, 0, 2, 2, 2, 1, 1, 1, 1)
    assert _check_cache(g, y, index, out["cached_log_prob"], prior=prior) > 10
    for text, p in out["grammar_prefix_prob_stolcke"].items():
        lp = grammar_prefix_log_prob(g, tuple(_prefix(text, index)))
        assert abs(math.exp(lp) - p) <= TOL, text


def test_pami_online_steps() -> None:
    d = _load("pami_test_parsing_example.json")
    g, _, index = _setup(d)
    online = OnlineParser(g, prior=True)
    for step in d["output"]["online_GEP_per_frame"]:
        s = online.push(step["frame_input"])
        assert s.t == step["t"]
        assert " ".join(s.prefix) == step["best_string"]
        assert abs(s.log_prob - step["log_prob"]) <= TOL
        assert s.exact
        # smoothing differs on purpose (see next_symbol_probs): < 1e-7
        assert np.allclose(s.next_probs, step["future_predict_next_symbol_dist"], atol=1e-7)
        for text, lp in step["log_prefix_prob"].items():
            got = online.node_log_probs(_prefix(text, index))
            if got is not None:  # our tree may keep other nodes than a fresh search
                assert abs(got[1] - lp) <= TOL, (step["t"], text)
        for text, p in step["grammar_prefix_prob_stolcke"].items():
            lp = grammar_prefix_log_prob(g, tuple(_prefix(text, index)))
            assert abs(math.exp(lp) - p) <= TOL


def test_bruteforce_crosscheck_rows() -> None:
    for case in _load("bruteforce_crosscheck.json"):
        d = _load(case["oracle_file"])
        g, y, index = _setup(d)
        prior = case["name"].endswith("_prior")
        for row in case["rows"]:
            col, pre = prefix_log_probs(g, y, _prefix(row["string"], index), prior=prior)
            assert abs(math.exp(col[-1]) - row["brute_parsing_prob"]) <= TOL, row["string"]
            if "brute_prefix_prob_noprior" in row and not prior:
                assert abs(math.exp(pre) - row["brute_prefix_prob_noprior"]) <= TOL


def test_shared_oracle_matches_the_copy(gep_oracle_dir: Path) -> None:
    shared = sorted(p.name for p in gep_oracle_dir.glob("*.json"))
    assert shared == FILES
    for name in shared:
        assert json.loads((gep_oracle_dir / name).read_text(encoding="utf-8")) == _load(name)
