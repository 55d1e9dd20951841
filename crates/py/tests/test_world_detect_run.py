"""The simulator, the detector and the closed loop from Python against the CLI."""

import numpy as np
import pytest

import vservo


def test_render_gives_numpy_images_and_true_boxes():
    world = vservo.World()
    rgb, depth, boxes = world.render("side")
    h, w = depth.shape
    assert rgb.dtype == np.uint8 and rgb.shape == (h, w, 3) and rgb.flags.c_contiguous
    assert depth.dtype == np.float32
    assert boxes and {"name", "class", "bbox", "pixels", "visible_fraction"} <= set(boxes[0])
    intr = world.intrinsics("side")
    assert (intr["width_px"], intr["height_px"]) == (w, h)
    # a true box covers pixels of finite depth
    x0, y0, x1, y1 = boxes[0]["bbox"]
    assert np.isfinite(depth[y0 : y1 + 1, x0 : x1 + 1]).any()
    q = world.joints.copy()
    q[0] += 0.2
    world.set_joints(q)
    assert np.array_equal(world.joints, q)
    rgb2, _, _ = world.render("hand")
    assert rgb2.shape[2] == 3


def test_the_committed_detector_finds_objects_and_copies_only_strided_input():
    world = vservo.World()
    rgb, _, truth = world.render("side")
    det = vservo.Detector("small-detr", threshold=0.3)
    out = det.detect(rgb)
    assert out["boxes"].shape == (len(out["scores"]), 4)
    assert len(out["scores"]) > 0
    assert set(out["classes"]) <= set(det.classes)
    assert np.all(np.diff(out["scores"]) <= 0)
    # a strided view of the same pixels gives the same detections
    wide = np.zeros((rgb.shape[0], rgb.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = rgb
    view = wide[:, ::2]
    assert not view.flags.c_contiguous
    again = det.detect(view)
    assert np.array_equal(again["boxes"], out["boxes"])


def test_run_equals_the_cli_report(cli, tmp_path):
    calls = []
    report, trace = vservo.run(seconds=6.0, seed=2, progress=lambda t, total: calls.append(t))
    # the library's default detector is the oracle; the CLI's is small-detr
    want = cli(
        "run", "--detector", "oracle", "--seconds", "6", "--seed", "2", "--no-animation",
        "--json", "--out", str(tmp_path),
    )
    volatile = {"wall_s", "real_time_factor", "stage_ms"}
    assert {k: v for k, v in report.items() if k not in volatile} == {
        k: v for k, v in want.items() if k not in volatile
    }
    frames = trace["frames"]
    assert frames["t"].dtype == np.float64 and len(frames["t"]) == len(calls) > 100
    assert np.all(np.diff(frames["t"]) > 0)
    assert frames["true_box"].shape == (len(frames["t"]), 4)
    assert "phase" in trace["control"]


def test_a_progress_callback_that_raises_stops_the_calls_and_is_raised():
    calls = []

    def progress(t, total):
        calls.append(t)
        raise KeyboardInterrupt("stop")

    with pytest.raises(KeyboardInterrupt):
        vservo.run(seconds=1.0, progress=progress)
    assert len(calls) == 1


def test_a_voc_set_written_and_evaluated_as_the_cli_does(cli, tmp_path):
    summary = vservo.voc_dataset(tmp_path / "voc", images=6, seed=3, close_views=0.5)
    assert summary["images"] == 6
    assert (tmp_path / "voc" / "ImageSets" / "Main" / "train.txt").is_file()
    got = vservo.evaluate("small-detr", tmp_path / "voc", split="train")
    want = cli(
        "detect", "eval", "--weights", "small-detr", "--data", str(tmp_path / "voc"),
        "--split", "train", "--json",
    )
    assert got == want
    with pytest.raises(ValueError):
        vservo.voc_dataset(tmp_path / "bad", images=0)
    with pytest.raises(ValueError):
        vservo.voc_dataset(tmp_path / "bad", images=1, close_views=2.0)
