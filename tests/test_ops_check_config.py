"""check-config == run's start-up checks (issue 15).

For every bad configuration below, ``check-config`` exits 78 (EX_CONFIG) and
names the key with a fix, AND ``run`` refuses with exactly the same problem
lines before the daemon is even built (no socket, no servo process). The same
good base configuration passes both (run reaches the daemon), so each case
fails for the defect it adds and nothing else.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tomllib
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import onnx
import pytest

from hrc.cli import human as human_cli
from hrc.cli import robot as robot_cli
from hrc.models import bundled
from hrc.ops.problems import EXIT_CONFIG
from hrc.robot.intent.build import build_step_model, random_weights
from hrc.robot.intent.model_spec import KEY_FEATURE_VERSION, ModelSpec
from hrc.robot.promp import load
from hrc.security.keyfile import generate_key_file
from hrc.settings import dumps_toml

REPO = Path(__file__).resolve().parents[1]
FOREIGN = "192.0.2.1"  # TEST-NET-1 (RFC 5737): never an address of this host

Config = dict[str, Any]
#: (tmp folder, the config to spoil, monkeypatch) -> where the problem must be named.
Spoil = Callable[[Path, Config, pytest.MonkeyPatch], str]


class NeverBuilt:
    """Stands in for the daemon class: a refused config must never get this far."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        raise AssertionError("the daemon was built although the configuration has problems")


class Recorder:
    """Stands in for the daemon class in the control case: records what run built."""

    built: ClassVar[list[object]] = []

    def __init__(self, config: object, **kwargs: object) -> None:
        Recorder.built.append(config)

    async def run(self) -> None:
        return None


def _missing(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    # None in sys.modules: `import X` raises ImportError, as without the package.
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)


def _promp(tmp: Path, name: str, **changes: Any) -> str:
    wave = load(bundled("wave.promp"))
    path = tmp / name
    dataclasses.replace(wave, **changes).save(path)
    return str(path)


def _promp_meta(tmp: Path, name: str, **meta: Any) -> str:
    """A ProMP file whose metadata says what ``ProMP`` itself would never write."""
    path = Path(_promp(tmp, name))
    with zipfile.ZipFile(path) as zf:
        arrays = {n.removesuffix(".npy"): zf.read(n) for n in zf.namelist()}
    with np.load(path) as z:
        old = json.loads(str(z["meta"]))
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in arrays.items():
            if n != "meta":
                zf.writestr(f"{n}.npy", data)
        out = tmp / "meta.npy"
        np.save(out, np.array(json.dumps({**old, **meta})))
        zf.write(out, "meta.npy")
    return str(path)


def _key(tmp: Path, name: str, key_id: int = 1) -> str:
    return str(generate_key_file(tmp / name, key_id).source)


def _unwritable(tmp: Path) -> str:
    if os.geteuid() == 0:  # root writes through modes: sysfs refuses new files even to root
        if not Path("/sys").is_dir():
            pytest.skip("no /sys to stand for a read-only folder")
        return "/sys/hrc-explain.jsonl"
    ro = tmp / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return str(ro / "explain.jsonl")


# -- the robot daemon -----------------------------------------------------------------


def robot_base(tmp: Path) -> Config:
    return {
        "network": {"bind_host": "127.0.0.1", "bind_port": 0},
        "intent": {"model": "bundled:intent.onnx"},
        "responses": {"wave": "bundled:wave.promp", "grab": "bundled:grab.promp"},
        "arm": {"kind": "sim"},
        "security": {"key_file": _key(tmp, "robot.key")},
    }


def r_key_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["security"]["key_file"] = str(tmp / "absent.key")
    return "[security] key_file"


def r_key_loose(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    Path(c["security"]["key_file"]).chmod(0o644)  # group and world readable
    return "[security] key_file"


def r_key_group_readable(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    Path(c["security"]["key_file"]).chmod(0o640)
    return "[security] key_file"


def r_key_wrong_length(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    p = tmp / "short.key"
    p.write_text("hrc-key-v1 1 " + "ab" * 16 + "\n")  # 16 bytes, a key is 32
    p.chmod(0o600)
    c["security"]["key_file"] = str(p)
    return "[security] key_file"


def r_no_key_not_insecure(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["security"] = {}
    return "[security] key_file"


def r_previous_key_same_id(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["security"]["previous_key_file"] = _key(tmp, "old.key", key_id=1)
    return "[security] previous_key_file"


def r_mcap_folder_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["taps"] = {"mcap_path": str(tmp / "no-such-folder" / "session.mcap")}
    return "[taps] mcap_path"


def r_mcap_extra_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    _missing(mp, "mcap", "mcap.writer")
    c["taps"] = {"mcap_path": str(tmp / "session.mcap")}
    return "[taps] mcap_path"


def r_lsl_extra_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    _missing(mp, "pylsl")
    c["taps"] = {"lsl": True}
    return "[taps] lsl"


def r_zenoh_extra_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    _missing(mp, "zenoh")
    c["taps"] = {"zenoh_connect": ["tcp/127.0.0.1:7447"]}
    return "[taps] zenoh_connect"


def r_zenoh_listen_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["taps"] = {"zenoh_listen": [f"tcp/{FOREIGN}:7447"]}
    return "[taps] zenoh_listen"


def r_zenoh_connect_no_port(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["taps"] = {"zenoh_connect": ["tcp/127.0.0.1"]}
    return "[taps] zenoh_connect"


def r_bind_host_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["network"]["bind_host"] = FOREIGN
    return "[network] bind_host"


def r_bad_port(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["network"]["bind_port"] = 70000
    return "[network] bind_port"


def r_unknown_key(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["servo"] = {"period": 4.0}
    return "[servo] period"


def r_grammar_does_not_parse(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    g = tmp / "bad.pcfg"
    g.write_text("%classes stand wave grab\nTASK -> 'stand' [0.5] ((\n")
    c["intent"].update(decoder="gep", grammar=str(g))
    return "[intent] grammar"


def r_grammar_names_unknown_class(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    g = tmp / "dance.pcfg"
    g.write_text("%classes stand dance\nTASK -> 'stand' 'dance' [1.0]\n")
    c["intent"].update(decoder="gep", grammar=str(g))
    return "[intent] grammar"


def r_grammar_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["intent"].update(decoder="gep", grammar=str(tmp / "absent.pcfg"))
    return "[intent] grammar"


def r_explain_folder_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["explain"] = {"log": str(tmp / "no-such-folder" / "explain.jsonl")}
    return "[explain] log"


def r_explain_not_writable(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["explain"] = {"log": _unwritable(tmp)}
    return "[explain] log"


def r_explain_is_a_folder(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["explain"] = {"log": str(tmp)}
    return "[explain] log"


def r_promp_leaves_joint_limits(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    wave = load(bundled("wave.promp"))
    w = wave.mean_w.copy()
    w[2 * wave.n_basis : 3 * wave.n_basis] += 3.0  # j3 ~3 rad up: its upper limit is 0.19
    c["responses"]["wave"] = _promp(tmp, "high.promp", mean_w=w)
    return "[responses] wave"


def r_promp_too_fast(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["responses"]["wave"] = _promp(tmp, "fast.promp", duration_s=0.05)  # the wave in 50 ms
    return "[responses] wave"


def r_promp_duration_absurd(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["responses"]["grab"] = _promp(tmp, "long.promp", duration_s=1e9)
    return "[responses] grab"


def r_promp_duration_zero(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["responses"]["wave"] = _promp_meta(tmp, "zero.promp", duration_s=0.0)
    return "[responses] wave"


def r_promp_duration_nan(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["responses"]["wave"] = _promp_meta(tmp, "nan.promp", duration_s=float("nan"))
    return "[responses] wave"


def r_promp_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["responses"]["wave"] = str(tmp / "absent.promp")
    return "[responses] wave"


def r_promp_not_a_promp(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    p = tmp / "junk.promp"
    p.write_bytes(b"not a zip")
    c["responses"]["grab"] = str(p)
    return "[responses] grab"


def r_model_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["intent"]["model"] = str(tmp / "absent.onnx")
    return "[intent] model"


def r_model_not_onnx(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    p = tmp / "junk.onnx"
    p.write_bytes(b"not onnx")
    c["intent"]["model"] = str(p)
    return "[intent] model"


def r_model_not_an_intent_model(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    model = build_step_model(random_weights((16, 8)), ModelSpec(layers=(16, 8)))
    for prop in model.metadata_props:
        if prop.key == KEY_FEATURE_VERSION:
            prop.value = "9"  # built for features this code does not make
    p = tmp / "other.onnx"
    onnx.save_model(model, p)
    c["intent"]["model"] = str(p)
    return "[intent] model"


def r_dashboard_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["dashboard"] = {"enabled": True, "bind": f"{FOREIGN}:8080"}
    return "[dashboard] bind"


ROBOT_CASES: list[Spoil] = [
    r_key_missing,
    r_key_loose,
    r_key_group_readable,
    r_key_wrong_length,
    r_no_key_not_insecure,
    r_previous_key_same_id,
    r_mcap_folder_missing,
    r_mcap_extra_missing,
    r_lsl_extra_missing,
    r_zenoh_extra_missing,
    r_zenoh_listen_foreign,
    r_zenoh_connect_no_port,
    r_bind_host_foreign,
    r_bad_port,
    r_unknown_key,
    r_grammar_does_not_parse,
    r_grammar_names_unknown_class,
    r_grammar_missing,
    r_explain_folder_missing,
    r_explain_not_writable,
    r_explain_is_a_folder,
    r_promp_leaves_joint_limits,
    r_promp_too_fast,
    r_promp_duration_absurd,
    r_promp_duration_zero,
    r_promp_duration_nan,
    r_promp_missing,
    r_promp_not_a_promp,
    r_model_missing,
    r_model_not_onnx,
    r_model_not_an_intent_model,
    r_dashboard_foreign,
]


# -- the human daemon -----------------------------------------------------------------


def human_base(tmp: Path) -> Config:
    c: Config = tomllib.loads((REPO / "daemons" / "human-sim.toml").read_text())
    c["security"] = {"key_file": _key(tmp, "human.key")}
    return c


def h_key_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["security"]["key_file"] = str(tmp / "absent.key")
    return "[security] key_file"


def h_key_loose(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    Path(c["security"]["key_file"]).chmod(0o604)  # world readable
    return "[security] key_file"


def h_no_key_not_insecure(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["security"] = {"insecure": False}
    return "[security] key_file"


def h_bad_port(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["network"]["bind_port"] = 0
    return "[network] bind_port"


def h_unknown_key(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["network"]["bind_prot"] = 47700
    return "[network] bind_prot"


def h_bind_host_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["network"]["bind_host"] = FOREIGN
    return "[network] bind_host"


def h_capture_folder_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["capture"] = {"path": str(tmp / "no-such-folder" / "session.pcapng")}
    return "[capture] path"


def h_capture_named_pcap(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["capture"] = {"path": str(tmp / "session.pcap")}  # several link types: pcapng only
    return "[capture] path"


def h_glove_capture_unnamed(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["glove"] = {"kind": "serial", "port": "/dev/null", "capture_path": str(tmp / "reads.cap")}
    return "[glove] capture_path"


def h_replay_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["glove"] = {"kind": "replay", "capture_path": str(tmp / "absent.pcapng")}
    return "[glove] capture_path"


def h_mcap_folder_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["taps"]["mcap_path"] = str(tmp / "no-such-folder" / "session.mcap")
    return "[taps] mcap_path"


def h_zenoh_extra_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    _missing(mp, "zenoh")
    c["taps"]["zenoh_listen"] = ["tcp/127.0.0.1:7447"]
    return "[taps] zenoh_listen"


def h_zenoh_listen_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["taps"]["zenoh_listen"] = [f"tcp/{FOREIGN}:7447"]
    return "[taps] zenoh_listen"


def h_vicon_sdk_missing(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    _missing(mp, "vicon_dssdk", "vicon_dssdk.ViconDataStream")
    c["mocap"] = {"kind": "vicon"}
    return "[mocap] kind"


def h_dashboard_foreign(tmp: Path, c: Config, mp: pytest.MonkeyPatch) -> str:
    c["dashboard"]["enabled"] = True
    c["dashboard"]["bind"] = f"{FOREIGN}:8080"
    return "[dashboard] bind"


HUMAN_CASES: list[Spoil] = [
    h_key_missing,
    h_key_loose,
    h_no_key_not_insecure,
    h_bad_port,
    h_unknown_key,
    h_bind_host_foreign,
    h_capture_folder_missing,
    h_capture_named_pcap,
    h_glove_capture_unnamed,
    h_replay_missing,
    h_mcap_folder_missing,
    h_zenoh_extra_missing,
    h_zenoh_listen_foreign,
    h_vicon_sdk_missing,
    h_dashboard_foreign,
]

DAEMONS = {
    "robot": (robot_cli.main, robot_base, "hrc.robot.daemon.RobotDaemon", "hrc-robot"),
    "human": (human_cli.main, human_base, "hrc.human.daemon.HumanDaemon", "hrc-human"),
}


def _write(tmp: Path, c: Config) -> Path:
    path = tmp / "daemon.toml"
    path.write_text(dumps_toml(c), encoding="utf-8")
    return path


def _problems(err: str) -> list[str]:
    lines = err.splitlines()
    assert lines, "no output"
    return lines[:-1]  # the last one is the summary


def _params() -> list[Any]:
    return [
        pytest.param(daemon, spoil, id=f"{daemon}-{spoil.__name__[2:]}")
        for daemon, cases in (("robot", ROBOT_CASES), ("human", HUMAN_CASES))
        for spoil in cases
    ]


@pytest.mark.parametrize(("daemon", "spoil"), _params())
def test_check_config_and_run_refuse_the_same_problem(
    daemon: str,
    spoil: Spoil,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    main, base, daemon_class, prog = DAEMONS[daemon]
    c = base(tmp_path)
    where = spoil(tmp_path, c, monkeypatch)
    cfg = _write(tmp_path, c)

    assert main(["check-config", "--config", str(cfg)]) == EXIT_CONFIG
    checked = capsys.readouterr()
    assert checked.out == ""  # no effective config for a config with problems
    problems = _problems(checked.err)
    named = [ln for ln in problems if ln.startswith(f"{cfg}: {where}: ")]
    assert named, checked.err
    assert all("(fix: " in ln for ln in problems), checked.err
    assert checked.err.splitlines()[-1].startswith(f"{prog}: check-config: {cfg}: ")
    assert "Traceback" not in checked.err

    monkeypatch.setattr(daemon_class, NeverBuilt)
    assert main(["run", "--config", str(cfg)]) == EXIT_CONFIG
    ran = capsys.readouterr()
    assert _problems(ran.err) == problems  # the very same problems, one line each
    assert ran.err.splitlines()[-1].startswith(f"{prog}: refusing to start: {cfg}: ")


@pytest.mark.parametrize("daemon", ["robot", "human"])
def test_the_good_base_passes_both(
    daemon: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    main, base, daemon_class, _ = DAEMONS[daemon]
    cfg = _write(tmp_path, base(tmp_path))
    assert main(["check-config", "--config", str(cfg)]) == 0
    out = capsys.readouterr()
    assert out.err == ""
    assert out.out.startswith(f"# effective hrc-{daemon} configuration")
    Recorder.built.clear()
    monkeypatch.setattr(daemon_class, Recorder)
    assert main(["run", "--config", str(cfg)]) == 0
    assert len(Recorder.built) == 1  # run got past the checks and built the daemon once


def test_every_problem_is_listed_not_just_the_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    c = robot_base(tmp_path)
    spoils = [
        r_unknown_key,
        r_bad_port,
        r_key_loose,
        r_model_not_onnx,
        r_promp_duration_absurd,
        r_explain_folder_missing,
        r_zenoh_listen_foreign,
    ]
    wheres = [s(tmp_path, c, monkeypatch) for s in spoils]
    cfg = _write(tmp_path, c)
    assert robot_cli.main(["check-config", "--config", str(cfg)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    problems = _problems(err)
    assert sorted(ln.split(": ")[1] for ln in problems) == sorted(wheres)
    assert err.splitlines()[-1] == f"hrc-robot: check-config: {cfg}: 7 configuration problems"


def test_run_checks_its_command_line_overrides_too(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _write(tmp_path, robot_base(tmp_path))
    monkeypatch.setattr("hrc.robot.daemon.RobotDaemon", NeverBuilt)
    mcap = tmp_path / "no-such-folder" / "x.mcap"
    assert robot_cli.main(["run", "--config", str(cfg), "--mcap", str(mcap)]) == EXIT_CONFIG
    (line,) = _problems(capsys.readouterr().err)
    assert line.startswith(f"{cfg}: [taps] mcap_path: directory {mcap.parent} does not exist")
    assert robot_cli.main(["run", "--config", str(cfg), "--dashboard", f"{FOREIGN}:0"]) == 78
    (line,) = _problems(capsys.readouterr().err)
    assert line.startswith(f"{cfg}: [dashboard] bind: {FOREIGN} is not an address of this host")


def test_a_file_that_is_not_toml_is_one_problem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[network\nbind_port = 1\n")
    assert robot_cli.main(["check-config", "--config", str(cfg)]) == EXIT_CONFIG
    (line,) = _problems(capsys.readouterr().err)
    assert line.startswith(f"{cfg}: not valid TOML")
    assert "(fix: correct the file" in line
