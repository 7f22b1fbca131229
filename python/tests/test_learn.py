"""simulate → Dataset → learn end to end on a tiny dataset (1 subject × 2 postures × 3 trials,
seconds): the run's arrays and rows, byte-identical tables to the `moirl` command's on the same
dataset, and Ctrl-C stopping a longer run cleanly."""

import json
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import moirl


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("learn") / "data"
    summary = moirl.simulate(out, subjects=1, postures=2, trials=3, seed=4, format="joints", quiet=True)
    assert summary["trials_written"] == 6
    return moirl.Dataset.load(out)


def test_the_dataset_as_arrays(dataset):
    assert len(dataset) == 6
    t = dataset.trials[0]
    assert t["kind"] == "joints" and t["q"].ndim == 2 and t["q"].shape[1] == 2
    assert t["time"].shape == (t["q"].shape[0],)
    demos = dataset.demonstrations()
    assert [d["id"] for d in demos][:2] == ["S01/P1/1", "S01/P1/2"]
    d = demos[0]
    assert d["q"].shape == d["v"].shape and d["dt"] == 0.01
    assert dataset.subjects[0]["id"] == "S01"


def test_learn_gives_the_run_the_command_gives(dataset, tmp_path, moirl_binary):
    run = moirl.learn(dataset, "sdpi", out=tmp_path / "py", quiet=True, jobs=1)
    assert run.protocols == ["sdpi", "oracle"]
    assert run.features == [
        "hand_velocity", "energy", "geodesic", "joint_acceleration",
        "torque_change", "joint_velocity", "torque",
    ]
    w = run.schedules["sdpi/S01"]
    assert w.ndim == 2 and w.shape[1] == 7 and (w >= 0).all()
    rows = [r for r in run.rmse if r["protocol"] == "sdpi"]
    assert len(rows) == 6 and sum(r["held_out"] for r in rows) == 4
    assert all(np.isfinite(r["mean_deg"]) for r in rows)
    assert run.failed == [] and "sdpi" in run.summary
    fit = next(f for f in run.fits if f["id"] == "sdpi/S01")
    assert fit["ocp_solves"] > 0 and fit["history"] and len(fit["training"]) == 2
    assert (tmp_path / "py" / "rmse.csv").is_file()
    # the command on the same dataset writes the same tables
    subprocess.run(
        [str(moirl_binary), "learn", "--dataset", str(dataset.dir), "--protocol", "sdpi",
         "--out", str(tmp_path / "cli"), "--quiet", "--jobs", "1"],
        check=True,
    )
    for name in ["rmse.csv", "predictions.csv", "weights.csv"]:
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    # the learned schedules are identical; only the wall times differ
    def untimed(path):
        def strip(v):
            if isinstance(v, dict):
                return {k: strip(x) for k, x in v.items() if k != "time_s"}
            if isinstance(v, list):
                return [strip(x) for x in v]
            return v
        return strip(json.loads(path.read_text()))
    assert untimed(tmp_path / "py" / "weights.json") == untimed(tmp_path / "cli" / "weights.json")
    again = moirl.Run.load(tmp_path / "cli")
    np.testing.assert_array_equal(again.schedules["sdpi/S01"], w)


def test_learn_refuses_bad_arguments(dataset, tmp_path):
    with pytest.raises(ValueError, match="unknown protocol 'spid'"):
        moirl.learn(dataset, "spid", out=tmp_path / "a", quiet=True)
    with pytest.raises(ValueError, match="unknown algorithm 'newton'"):
        moirl.learn(dataset, "sdpi", out=tmp_path / "b", algorithm="newton", quiet=True)
    with pytest.raises(ValueError, match="jobs"):
        moirl.learn(dataset, "sdpi", out=tmp_path / "c", jobs=0, quiet=True)


def test_ctrl_c_stops_a_long_run_cleanly(dataset, tmp_path):
    out = tmp_path / "interrupted"
    # Ctrl-C as a terminal delivers it: a shell's background job inherits SIGINT ignored, and
    # Python then keeps it ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            # every protocol on one thread: ~30 s uninterrupted on the build machine
            moirl.learn(dataset, "sdpd,sdpi,sipi,baseline", out=out, jobs=1, quiet=True)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    elapsed = time.monotonic() - start
    assert elapsed < 8.0, f"the run took {elapsed:.1f} s to stop"
    # the run folder is a resumable run without tables
    assert (out / "run.json").is_file()
    assert not (out / "rmse.csv").exists()
