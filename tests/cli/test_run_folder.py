"""All-or-nothing run folders (issue 11 items 1, 2, 8): staging + manifest, --force keeps
the user's files, failures and interrupts never leave a folder mixing two runs, the lock,
umask modes, unwritable outputs refused before the work."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.errors import InputError
from dbbcal.run_folder import MANIFEST, RunFolder, check_run_folder, read_manifest

SRC = str(Path(__file__).resolve().parents[2] / "src")
pytestmark = pytest.mark.xdist_group("cli-run_folder")
"""Keeps this module on one xdist worker: its ``campaign4`` and ``calibrated4`` fixtures
are built once."""


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _write_run(target, files: dict[str, str], force=False, verb="test"):
    with RunFolder(target, force, verb) as run:
        for rel, text in files.items():
            p = run.path / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
    return run


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_new_folder_gets_manifest_last_and_nothing_left_beside(tmp_path):
    run = _write_run(tmp_path / "out", {"a.txt": "1", "figures/b.png": "2"})
    man = read_manifest(tmp_path / "out")
    assert man["run_id"] == run.run_id and man["verb"] == "test"
    assert [f["path"] for f in man["files"]] == ["a.txt", "figures/b.png"]
    assert check_run_folder(tmp_path / "out") == []
    assert _leftovers(tmp_path) == []  # no staging folder, no lock file


def test_force_replaces_only_the_previous_runs_files(tmp_path):
    out = tmp_path / "out"
    _write_run(out, {"calibrated_robot.toml": "run 1", "report.html": "run 1",
                     "figures/polar_P01.png": "run 1"})
    (out / "notes.txt").write_text("mine")
    (out / "figures" / "mine.png").write_text("mine")
    with pytest.raises(InputError, match=r"not empty.*--force"):
        RunFolder(out, force=False)
    run2 = _write_run(out, {"report.html": "run 2", "results.json": "{}"}, force=True)
    assert not (out / "calibrated_robot.toml").exists()  # run 1's, not written by run 2
    assert not (out / "figures" / "polar_P01.png").exists()
    assert (out / "report.html").read_text() == "run 2"
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "figures" / "mine.png").read_text() == "mine"
    assert read_manifest(out)["run_id"] == run2.run_id
    assert check_run_folder(out) == []


def test_force_does_not_replace_another_verbs_run(tmp_path, campaign4):
    """calibrate --out CAMPAIGN_FOLDER --force must not remove the campaign's CSVs."""
    folder = tmp_path / "camp"
    shutil.copytree(campaign4.parent, folder)
    r = invoke("calibrate", campaign4, "--out", folder, "--force")   # another verb's run
    assert r.exit_code == 2 and "simulate campaign" in r.output, r.output
    r = invoke("calibrate", folder / "campaign.toml", "--out", folder, "--force")
    assert r.exit_code == 2 and "is the folder of CAMPAIGN.toml" in r.output, r.output
    assert check_run_folder(folder) == []


def test_failed_run_leaves_target_absent_or_old(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), RunFolder(out) as run:
        (run.path / "a.txt").write_text("x")
        raise RuntimeError("computation failed")
    assert not out.exists() and _leftovers(tmp_path) == []
    first = _write_run(out, {"a.txt": "old"})
    with pytest.raises(KeyboardInterrupt), RunFolder(out, force=True, verb="test") as run:
        (run.path / "a.txt").write_text("new")
        raise KeyboardInterrupt
    assert (out / "a.txt").read_text() == "old"
    assert read_manifest(out)["run_id"] == first.run_id and check_run_folder(out) == []


def test_two_runs_at_once_cannot_both_write(tmp_path):
    out = tmp_path / "out"
    first = RunFolder(out)
    with pytest.raises(InputError, match="another dbbcal run"):
        RunFolder(out, force=True)
    (first.path / "a.txt").write_text("1")
    first.commit()
    with pytest.raises(InputError, match="not empty"):
        RunFolder(out)


def test_manifest_cannot_delete_outside_the_folder(tmp_path):
    out = tmp_path / "out"
    _write_run(out, {"a.txt": "1"})
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    man = read_manifest(out)
    man["files"].append({"path": "../victim.txt", "sha256": "", "bytes": 4})
    (out / MANIFEST).write_text(json.dumps(man))
    _write_run(out, {"b.txt": "2"}, force=True)
    assert victim.read_text() == "keep"


def test_modes_follow_the_umask_also_when_replacing(tmp_path):
    old = os.umask(0o027)
    try:
        out = tmp_path / "out"
        _write_run(out, {"a.txt": "1"})
        from dbbcal.fileio import atomic_write_text

        atomic_write_text(out / "b.txt", "x")
        assert (out / "b.txt").stat().st_mode & 0o777 == 0o640
        assert out.stat().st_mode & 0o777 == 0o750
        os.umask(0o002)
        atomic_write_text(out / "b.txt", "y", force=True)
        assert (out / "b.txt").stat().st_mode & 0o777 == 0o664
    finally:
        os.umask(old)


@pytest.fixture(scope="module")
def campaign4(tmp_path_factory):
    base = tmp_path_factory.mktemp("c4")
    r = invoke("simulate", "campaign", "--out", base / "s4", "--seed", 2, "--planes",
               "1,5,26,30", "--samples", 72, "--no-lines", "--quiet")
    assert r.exit_code == 0, r.output
    return base / "s4" / "campaign.toml"


@pytest.fixture(scope="module")
def calibrated4(campaign4, tmp_path_factory):
    """A complete ``dbbcal calibrate`` run folder of ``campaign4`` (run 1 of the tests
    that run again over it). Read-only: a test copies it (:func:`_run_1_at`); a run folder
    holds no path of its own (the manifest lists relative paths), so the copy is that run
    1, and the calibration is computed once instead of once per test."""
    out = tmp_path_factory.mktemp("cal4") / "cal"
    r = invoke("calibrate", campaign4, "--out", out, "--quiet")
    assert r.exit_code == 0, r.output
    return out


def _run_1_at(calibrated4: Path, out: Path) -> Path:
    """A copy of the run folder ``calibrated4`` at ``out``, checked complete."""
    shutil.copytree(calibrated4, out)
    assert check_run_folder(out) == []
    return out


def test_issue_example_failed_force_run_does_not_keep_run_1(tmp_path, campaign4, calibrated4):
    out = _run_1_at(calibrated4, tmp_path / "cal")
    assert (out / "calibrated_robot.toml").exists() and check_run_folder(out) == []
    (out / "my-notes.txt").write_text("keep me")
    r = invoke("calibrate", campaign4, "--out", out, "--force", "--noise", 1,
               "--max-std", 1e-9, "--quiet")
    assert r.exit_code == 1
    assert not (out / "calibrated_robot.toml").exists()
    assert not list((out / "figures").glob("polar_*.png"))
    res = json.loads((out / "results.json").read_text())
    assert res["status"]["ok"] is False
    assert check_run_folder(out) == [] and (out / "my-notes.txt").read_text() == "keep me"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("verb", [
    ["calibrate", "CAMPAIGN", "--out", "{bad}"],
    ["simulate", "campaign", "--out", "{bad}", "--planes", "1"],
    ["demo", "--out", "{bad}"],
    ["reproduce", "--out", "{bad}"],
    ["verify", "CSV", "--length", "150", "--out", "{bad}"],
    ["circle", "evaluate", "CSV", "--length", "150", "--plot", "{bad}.png"],
])
def test_unwritable_outputs_exit_2_before_the_work(verb, campaign4, monkeypatch):
    csv = campaign4.parent / "P01-ccw.csv"
    args = [a.replace("CAMPAIGN", str(campaign4)).replace("CSV", str(csv))
            .replace("{bad}", "/proc/dbbcal-x") for a in verb]
    # refused before the computation: the verbs' first expensive steps must not run
    import dbbcal.cli.demo as demo
    import dbbcal.cli.verify as verify
    import dbbcal.simulate.campaign as simulate_campaign
    import dbbcal.simulate.reproduction as reproduction
    import dbbcal.workflow.calibration_run as calibration_run
    import dbbcal.workflow.circle_figures as circle_figures
    import dbbcal.workflow.verification as verification

    def computed(*_a, **_k):
        raise AssertionError("the verb started computing before refusing its output")

    # each name patched in the modules that call it (they import it at their top)
    for mod, name in ((calibration_run, "calibrate_campaign"), (demo, "run_experiment"),
                      (reproduction, "run_experiment"), (verification, "evaluate_circle"),
                      (circle_figures, "evaluate_circle"), (verify, "evaluate_verification"),
                      (simulate_campaign, "build_campaign")):
        assert callable(getattr(mod, name))
        monkeypatch.setattr(mod, name, computed)
    r = invoke(*args)
    assert r.exit_code == 2, r.output
    assert "/proc/dbbcal-x" in r.output and "Traceback" not in r.output


def test_compensate_unwritable_out_exits_2(tmp_path, campaign4):
    prog = tmp_path / "p.csv"
    prog.write_text("q1,q2,q3,q4,q5,q6\n0,10,-10,0,10,0\n")
    model = campaign4.parent / "true_robot.toml"
    r = invoke("compensate", "--model", model, "--nominal", "epson-c4-a901", "--program",
               prog, "--out", "/proc/dbbcal-x/p.csv")
    assert r.exit_code == 2 and "/proc/dbbcal-x" in r.output, r.output


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_exit_2(tmp_path, campaign4):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = invoke("calibrate", campaign4, "--out", ro / "cal")
        assert r.exit_code == 2 and str(ro) in r.output
    finally:
        ro.chmod(0o755)


def _env():
    return {**os.environ, "PYTHONPATH": SRC, "OPENBLAS_NUM_THREADS": "1"}


def _interrupt(args, cwd, delay_s):
    p = subprocess.Popen([sys.executable, "-m", "dbbcal", *map(str, args)], cwd=cwd,
                         env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    # python -m re-kills itself with SIGINT after an interrupt (-2 here, 130 in a shell)
    return (130 if p.returncode == -signal.SIGINT else p.returncode), err


def _absent_old_or_complete(folder: Path, old_run_id: str | None):
    """The folder is absent, exactly the old run, or a complete new run."""
    if not folder.exists():
        assert old_run_id is None
        return "absent"
    assert check_run_folder(folder) == [], check_run_folder(folder)
    man = read_manifest(folder)
    listed = {f["path"] for f in man["files"]} | {MANIFEST, "user.txt"}
    present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    assert present <= listed, present - listed  # no file of another run
    return "old" if man["run_id"] == old_run_id else "new"


@pytest.mark.slow
@pytest.mark.parametrize("delay_s", [1.0, 3.0])
def test_sigint_calibrate_leaves_absent_old_or_complete(tmp_path, campaign4, delay_s):
    out = tmp_path / "cal"
    args = ["calibrate", campaign4, "--out", out, "--quiet"]
    rc, err = _interrupt(args, tmp_path, delay_s)
    assert rc in (0, 130) and "Traceback" not in err, err
    _absent_old_or_complete(out, None)
    if not out.exists():
        assert subprocess.run([sys.executable, "-m", "dbbcal", *map(str, args)], cwd=tmp_path,
                              env=_env(), capture_output=True).returncode == 0
    (out / "user.txt").write_text("mine")
    old = read_manifest(out)["run_id"]
    rc, err = _interrupt([*args, "--force", "--method", "paper"], tmp_path, delay_s)
    # the paper's solver does not converge on this campaign: a run the signal does not
    # reach in time ends with exit 1 and a complete folder
    assert rc in (0, 1, 130) and "Traceback" not in err, err
    _absent_old_or_complete(out, old)
    assert (out / "user.txt").read_text() == "mine"
    assert _leftovers(tmp_path) == []


def _interrupt_at_write(monkeypatch, calls: int) -> dict:
    """Make the ``calls``-th file write raise KeyboardInterrupt (Ctrl-C); returns the
    counter ``{"k": writes so far}``."""
    import dbbcal.fileio as fio

    real_write = fio.atomic_write_bytes
    n = {"k": 0}

    def flaky(path, data, force=True):
        n["k"] += 1
        if n["k"] == calls:
            raise KeyboardInterrupt
        return real_write(path, data, force=force)

    monkeypatch.setattr(fio, "atomic_write_bytes", flaky)
    # modules that imported the writer at their top hold their own name for it
    for name, module in list(sys.modules.items()):
        if name.startswith("dbbcal.") and getattr(module, "atomic_write_bytes", None) is real_write:
            monkeypatch.setattr(module, "atomic_write_bytes", flaky)
    return n


@pytest.mark.parametrize("calls", [0, 1, 4, 9])
def test_interrupted_demo_while_writing_leaves_old_run(tmp_path, monkeypatch, calls):
    """demo interrupted during the experiment (0) or at the n-th file it writes (after the
    experiment, a small one)."""
    import dbbcal.cli.demo as demo
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM

    real = demo.run_experiment

    def small(cfg, progress=None):
        from dataclasses import replace

        if calls == 0:
            raise KeyboardInterrupt

        return real(replace(cfg, centres_mm=PAPER_CENTRES_MM[[0, 5, 24, 29]],
                            names=["P01", "P06", "P25", "P30"], offplane_dz_mm=(),
                            offplane_planes=(), calibrate_on=None), progress=progress)

    monkeypatch.setattr(demo, "run_experiment", small)   # the name the demo verb calls
    out = tmp_path / "demo"
    _write_run(out, {"results.json": "{}", "report.html": "old"}, verb="demo")
    old = read_manifest(out)["run_id"]
    _interrupt_at_write(monkeypatch, calls)
    r = invoke("demo", "--out", out, "--force", "--quiet")
    assert r.exit_code == 130, r.output
    assert _absent_old_or_complete(out, old) == "old"
    assert (out / "report.html").read_text() == "old"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("calls", [1, 3, 8])
def test_calibrate_interrupted_while_writing_the_report_keeps_the_old_run(
        tmp_path, monkeypatch, campaign4, calibrated4, calls):
    """Ctrl-C after "writing the report": at the n-th file written, over a previous run
    (a copy of ``calibrated4``)."""
    out = _run_1_at(calibrated4, tmp_path / "cal")
    old = read_manifest(out)["run_id"]
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    n = _interrupt_at_write(monkeypatch, calls)
    r = invoke("calibrate", campaign4, "--out", out, "--force", "--method", "paper",
               "--quiet")
    assert r.exit_code == 130 and n["k"] >= calls, r.output
    assert _absent_old_or_complete(out, old) == "old"
    assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert _leftovers(tmp_path) == []
