"""The dataset and the predictors from Python against the CLI and the Rust tests' line."""

import numpy as np
import pytest

import vservo


def test_the_dataset_equals_the_clis_csv(tmp_path):
    import subprocess

    from conftest import cli_path

    cols, meta = vservo.dataset(trajectories=3, seed=4, joints=True)
    csv = tmp_path / "d.csv"
    subprocess.run(
        [str(cli_path()), "plan", "dataset", "--trajectories", "3", "--seed", "4", "--joints",
         "--out", str(csv)],
        check=True,
        capture_output=True,
    )
    header = csv.read_text().splitlines()[0].split(",")
    want = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert list(cols) == header == meta["columns"]
    assert len(cols["t"]) == meta["rows"] == len(want)
    for k, name in enumerate(header):
        assert np.array_equal(cols[name].astype(np.float64), want[:, k]), name
    assert cols["traj_id"].dtype == np.int64


def test_bilstm_kan_continues_a_straight_line():
    p = vservo.Predictor("bilstm-kan")
    w, h, dt = p.window, p.horizon, p.period
    t = np.arange(w) * dt
    history = np.stack([0.8 + 0.2 * t, np.full(w, 0.1), np.full(w, 0.9)], axis=1)
    out = p.predict(history)
    assert out.shape == (h, 3)
    want_x = 0.8 + 0.2 * (t[-1] + dt * np.arange(1, h + 1))
    assert np.abs(out[:, 0] - want_x).max() < 0.005
    assert np.abs(out[:, 1:] - history[-1, 1:]).max() < 0.005
    with pytest.raises(ValueError):
        p.predict(history[:-1])
    bad = history.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError):
        p.predict(bad)
    with pytest.raises(ValueError):
        vservo.Predictor("no-such-model")
    with pytest.raises(ValueError):
        vservo.Predictor("none")
    with pytest.raises(ValueError):
        vservo.dataset(trajectories=0)


def test_a_trajectory_equals_the_clis(cli, tmp_path):
    tr = vservo.trajectory(seed=7)
    want = cli("plan", "trajectory", "--seed", "7", "--json", "--out", str(tmp_path))
    assert tr["before"] == want["before"] and tr["after"] == want["after"]
    assert tr["gap_to_exact"] == want["gap_to_exact"]
    assert tr["reference_total"] == want["reference_total"]
    s = tr["samples"]
    assert s["q"].shape == (len(s["t"]), 6) and np.all(np.diff(s["t"]) > 0)
    # the samples start and end at rest on the first and last waypoint
    assert np.allclose(s["q"][0], tr["waypoints"][0]) and np.allclose(s["q"][-1], tr["waypoints"][3])
    assert np.allclose(s["qd"][[0, -1]], 0.0, atol=1e-9)
    assert abs(s["t"][-1] - sum(tr["after"])) < 0.05
    with pytest.raises(ValueError):
        vservo.trajectory(speed_scale=1.5)
