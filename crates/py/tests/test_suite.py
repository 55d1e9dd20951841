"""vservo.suite: the suite's shards on a local Ray instance merge into the single-process
result."""

import json

import pytest

import vservo.suite


def small_config():
    cfg = vservo.suite.config()
    cfg.update(
        scenarios=["static"],
        latencies=[0, 2],
        predictors=["none", "hold"],
        detectors=["oracle"],
        probe_detectors=[],
        seeds=1,
        static_seeds=1,
    )
    return cfg


def stable(result):
    """The result without wall-clock figures (they differ run to run)."""

    def strip(x):
        if isinstance(x, dict):
            return {
                k: strip(v)
                for k, v in x.items()
                if k not in {"wall_s", "real_time_factor", "stage_ms"}
            }
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip(result)


@pytest.fixture(scope="module")
def single():
    return vservo.suite.run(small_config(), shards=1, executor="local")


def test_ray_shards_merge_into_the_single_process_result(single, tmp_path):
    import ray  # CI installs it (.ci/run): a missing Ray fails here

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        merged = vservo.suite.run(small_config(), shards=3, executor="ray", out=str(tmp_path))
    finally:
        ray.shutdown()
    a, b = stable(single), stable(merged)
    assert a["cases"] == b["cases"]
    assert a["rows"] == b["rows"]
    on_disk = json.loads((tmp_path / "suite.json").read_text())
    assert stable(on_disk)["rows"] == b["rows"]
    assert "|" in (tmp_path / "suite.md").read_text()


def test_local_shards_merge_too(single):
    merged = vservo.suite.run(small_config(), shards=2, executor="local")
    assert stable(merged)["rows"] == stable(single)["rows"]
    with pytest.raises(ValueError):
        vservo.suite.run(small_config(), executor="slurm")
