"""A wear run killed at any moment resumes to the same files as an uninterrupted one; nothing is left
behind; one job per results folder; a checkpoint that is damaged, edited, foreign or a symlink is refused.

Compared files: every file of the results folder byte for byte, except what records when and how long a
run took: ``runtime_s`` and ``solve_runtime_s`` and ``provenance.created_utc`` of ``summary.json``, the
``created_utc`` line of the ``config.toml`` header and the ``seconds`` column of ``history.csv`` (a step
computed after the resume takes another time); in ``report.html``, the lines that show those times, the
wear-step table (its rows end in the step's seconds: the same numbers are compared in ``history.csv``) and
the file sizes.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from warpwear.config import load_config
from warpwear.errors import CheckpointError, OutputError
from warpwear.io import write_toml
from warpwear.io.guard import lock_path, output_lock
from warpwear.jobs.wear import checkpoint_path, run_wear
from warpwear.wear import checkpoint as ckpt_module

ROOT = Path(__file__).resolve().parents[1]
SMALL = {
    "implant": {"inlay_resolution_mm": 1.8, "femur_resolution_mm": 1.0},
    "loading": {"increments": 40},
    "run": {"cycles": 1e6},
    "output": {"figures": True, "vtu": True},
}


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """The small run's configuration file and its uninterrupted results folder."""
    base = tmp_path_factory.mktemp("resume")
    path = write_toml(base / "small.toml", SMALL)
    ref = base / "reference"
    result = run_wear(load_config(path), out_dir=ref)
    return {"base": base, "config": path, "reference": ref, "steps": len(result.state.history)}


#: lines of report.html that show a time or a size that depends on one: the run time and creation time, the
#: rows of the wear-step table (their last cell is the step's seconds) and of the file table (sizes)
_TIMED = re.compile(
    rb"runtime_s|created_utc|seconds|^<tr><td class=\"num\">|^<tr><td>[^<]+\.[a-z]+</td><td class=\"num\">"
)


def _normalised(folder: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(folder.iterdir()):
        data = p.read_bytes()
        if p.name == "summary.json":
            d = json.loads(data)
            for key in ("runtime_s", "solve_runtime_s"):
                d.pop(key, None)
            d.get("provenance", {}).pop("created_utc", None)
            data = json.dumps(d, sort_keys=True).encode()
        elif p.name == "config.toml":
            data = b"\n".join(line for line in data.split(b"\n") if b"created_utc" not in line)
        elif p.name == "report.html":  # the same, minus the run times, creation time and file sizes it shows
            data = b"\n".join(line for line in data.split(b"\n") if not _TIMED.search(line))
        elif p.name == "history.csv":
            rows = list(csv.reader(io.StringIO(data.decode())))
            j = rows[0].index("seconds")
            data = "\n".join(",".join(r[:j] + r[j + 1 :]) for r in rows).encode()
        out[p.name] = data
    return out


def _assert_same_results(folder: Path, reference: Path) -> None:
    got, want = _normalised(folder), _normalised(reference)
    assert sorted(got) == sorted(want)
    differ = [name for name in want if got[name] != want[name]]
    assert not differ, f"files differ from the uninterrupted run: {differ}"


def _nothing_else_beside(folder: Path) -> None:
    """Beside a finished results folder: no checkpoint, no lock, no hidden temporary, no .previous copy."""
    siblings = [p.name for p in folder.parent.iterdir() if p.name.startswith((folder.name, f".{folder.name}"))]
    assert siblings == [folder.name], siblings


class Killed(BaseException):
    """Stands for kill -9: not an Exception, so no handler of warpwear's catches it."""


def test_kill_after_every_wear_step_resumes_to_the_same_files(tmp_path, monkeypatch):
    """Killed after the checkpoint of step k, for every k, the resumed run writes the reference files (the
    state a kill leaves after step k is that step's checkpoint: one run keeps a copy of each)."""
    import shutil

    config = write_toml(tmp_path / "small.toml", {**SMALL, "output": {"figures": False, "vtu": True}})
    reference = tmp_path / "reference"
    real_save = ckpt_module.save_checkpoint
    kept = []

    def keeping_save(state, path, **kwargs):
        real_save(state, path, **kwargs)
        kept.append(shutil.copyfile(path, tmp_path / f"after-step-{len(kept) + 1}.npz"))

    monkeypatch.setattr(ckpt_module, "save_checkpoint", keeping_save)
    run_wear(load_config(config), out_dir=reference)
    monkeypatch.undo()
    assert len(kept) >= 5
    for k, copy in enumerate(kept, start=1):
        out = tmp_path / f"killed-{k}"
        shutil.copyfile(copy, checkpoint_path(out))
        run_wear(load_config(config), out_dir=out, resume=True)
        _assert_same_results(out, reference)
        _nothing_else_beside(out)


def test_kill_during_the_final_write_resumes_to_the_same_files(case, monkeypatch):
    """Killed while the results folder is written (the hidden temporary folder stays, as after kill -9), the
    resumed run removes it and writes the reference files: the last cycle is recomputed on the surface it
    was solved on, from the same start."""
    import warpwear.io
    import warpwear.io.files as files

    out = case["base"] / "killed-final"
    real_csv = warpwear.io.write_csv

    def dying_csv(path, *args, **kwargs):
        if Path(path).name == "kinematics.csv":
            raise Killed
        return real_csv(path, *args, **kwargs)

    monkeypatch.setattr(warpwear.io, "write_csv", dying_csv)
    monkeypatch.setattr(files.shutil, "rmtree", lambda *a, **k: None)  # kill -9 cleans nothing up
    with pytest.raises(Killed):
        run_wear(load_config(case["config"]), out_dir=out)
    monkeypatch.undo()
    assert list(out.parent.glob(f".{out.name}.tmp-*")), "the killed write should have left its temporary folder"
    run_wear(load_config(case["config"]), out_dir=out, resume=True)
    _assert_same_results(out, case["reference"])
    _nothing_else_beside(out)


def test_kill_between_the_final_rename_and_the_checkpoint_removal(case, monkeypatch):
    """Killed after the results folder is in place but before its checkpoint is removed, a resume finds the
    results written: it removes the checkpoint and leaves the folder as it is (no .previous copy)."""
    out = case["base"] / "killed-unlink"
    real_unlink = Path.unlink

    def dying_unlink(self, *args, **kwargs):
        if self.name.endswith(".checkpoint.npz"):
            raise Killed
        return real_unlink(self, *args, **kwargs)

    monkeypatch.setattr(Path, "unlink", dying_unlink)
    with pytest.raises(Killed):
        run_wear(load_config(case["config"]), out_dir=out)
    monkeypatch.undo()
    before = (out / "summary.json").read_bytes()
    run_wear(load_config(case["config"]), out_dir=out, resume=True)
    assert (out / "summary.json").read_bytes() == before
    _nothing_else_beside(out)


def test_sigkill_of_the_command_resumes_to_the_same_files(case):
    """A real `kill -9` of `warpwear run` after its second wear step: the resumed run writes the reference."""
    out = case["base"] / "sigkill"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    cmd = [sys.executable, "-m", "warpwear.cli", "run", str(case["config"]), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = checkpoint_path(out)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ckpt.exists() and ckpt_module.checkpoint_summary(ckpt).startswith(("2 ", "3 ", "4 ")):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    run_wear(load_config(case["config"]), out_dir=out, resume=True)
    _assert_same_results(out, case["reference"])
    _nothing_else_beside(out)


def test_a_second_job_on_a_locked_folder_is_refused(case, tmp_path):
    """While one job holds a results folder, another (here with another configuration) is refused, naming it."""
    out = tmp_path / "busy"
    other = load_config(case["config"])
    other = other.replace(contact=other.contact.replace(friction_coefficient=0.05))
    with output_lock(out, job="warpwear run (test)"):
        with pytest.raises(OutputError, match="another warpwear job.*warpwear run \\(test\\)"):
            run_wear(other, out_dir=out)
    assert not out.exists() and not checkpoint_path(out).exists() and not lock_path(out).exists()


def test_another_configuration_cannot_take_over_a_killed_runs_checkpoint(case, monkeypatch):
    """Two runs with different configurations on one folder: the second cannot overwrite the first's
    checkpoint (without --resume it is told to resume or restart; with it, that it is another
    configuration's), and the first still resumes to its reference."""
    out = case["base"] / "shared"
    real_save = ckpt_module.save_checkpoint

    def dying_save(*args, **kwargs):
        real_save(*args, **kwargs)
        raise Killed

    monkeypatch.setattr(ckpt_module, "save_checkpoint", dying_save)
    with pytest.raises(Killed):
        run_wear(load_config(case["config"]), out_dir=out)
    monkeypatch.undo()
    other = load_config(case["config"])
    other = other.replace(contact=other.contact.replace(friction_coefficient=0.05))
    with pytest.raises(CheckpointError, match="holds an interrupted run.*--resume"):
        run_wear(other, out_dir=out)
    with pytest.raises(CheckpointError, match="another configuration"):
        run_wear(other, out_dir=out, resume=True)
    run_wear(load_config(case["config"]), out_dir=out, resume=True)
    _assert_same_results(out, case["reference"])


def test_a_symlinked_checkpoint_is_refused_and_its_target_untouched(tmp_path):
    """A symlink at <out>.checkpoint.npz is refused before any work; the file it points to keeps its bytes."""
    out = tmp_path / "r"
    target = tmp_path / "precious.txt"
    target.write_text("four days of results")
    os.symlink(target, checkpoint_path(out))
    cfg = load_config(write_toml(tmp_path / "c.toml", SMALL))
    for resume in (False, True):
        with pytest.raises(CheckpointError, match="symbolic link"):
            run_wear(cfg, out_dir=out, resume=resume)
    assert target.read_text() == "four days of results" and not out.exists()


def _one_step_checkpoint(tmp_path) -> tuple[Path, object]:
    from warpwear.build import setup, wear_simulation
    from warpwear.wear.simulate import WearState

    cfg = load_config(write_toml(tmp_path / "c.toml", SMALL))
    s = setup(cfg)
    sim = wear_simulation(s)
    state, _, _ = sim.step(WearState.initial(sim.base.node_count))
    path = checkpoint_path(tmp_path / "r")
    state.save(path, sim.fingerprint, inputs=ckpt_module.inputs_digest(s.implant, s.bc))
    return path, cfg


def test_damaged_truncated_edited_or_foreign_checkpoints_are_refused(tmp_path):
    """Truncated, a flipped byte, an array edited (digest), a mesh of another size, not a checkpoint at all:
    each is refused on --resume with what to do, and the file is left as it was."""
    path, cfg = _one_step_checkpoint(tmp_path)
    good = path.read_bytes()
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    edited = dict(arrays, wear=arrays["wear"] * 1.01)
    resized = dict(arrays, wear=arrays["wear"][:-1], creep=arrays["creep"][:-1])
    resized["digest"] = np.asarray(ckpt_module._digest({k: v for k, v in resized.items() if k != "digest"}))

    def npz(d):
        buf = io.BytesIO()
        np.savez(buf, **d)
        return buf.getvalue()

    cases = {
        "truncated": (good[: len(good) // 2], "damaged or truncated"),
        "flipped": (good[:200] + bytes([good[200] ^ 0xFF]) + good[201:], "damaged|edited"),
        "edited": (npz(edited), "edited or damaged"),
        "resized": (npz(resized), "inconsistent"),
        "text": (b"not a checkpoint\n", "damaged or truncated"),
    }
    for name, (data, message) in cases.items():
        path.write_bytes(data)
        with pytest.raises(CheckpointError, match=message):
            run_wear(cfg, out_dir=tmp_path / "r", resume=True)
        assert path.read_bytes() == data, name


def test_resume_with_changed_input_files_is_refused(tmp_path):
    """A waveform file edited in place since the checkpoint (same configuration text, other inputs)."""
    from warpwear.waveforms import iso14243_1, write_csv

    write_csv(iso14243_1(), tmp_path / "w.csv")
    cfg_path = write_toml(
        tmp_path / "c.toml", {**SMALL, "loading": {"kind": "csv", "file": "w.csv", "increments": 40}}
    )
    from warpwear.build import setup, wear_simulation
    from warpwear.wear.simulate import WearState

    s = setup(load_config(cfg_path))
    sim = wear_simulation(s)
    state, _, _ = sim.step(WearState.initial(sim.base.node_count))
    state.save(checkpoint_path(tmp_path / "r"), sim.fingerprint, inputs=ckpt_module.inputs_digest(s.implant, s.bc))
    write_csv(iso14243_1(axial_peak_N=2700.0), tmp_path / "w.csv")
    with pytest.raises(CheckpointError, match="other input files"):
        run_wear(load_config(cfg_path), out_dir=tmp_path / "r", resume=True)
