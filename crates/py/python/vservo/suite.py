"""The benchmark suite (``vservo run --suite``) from Python, in-process or on Ray.

The suite's matrix (scenarios x latencies x predictors x detectors x seeds) is cut into shards,
the CLI's ``--shard K/N`` slices; each shard runs in one call of the Rust suite, and the shards'
results merge into the object of the CLI's ``suite.json`` (``vservo run --merge``).

>>> import vservo.suite
>>> cfg = vservo.suite.config()
>>> cfg.update(scenarios=["static"], latencies=[0], predictors=["none"], seeds=2, static_seeds=2)
>>> result = vservo.suite.run(cfg, shards=2, executor="ray")      # or executor="local"
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

from . import _vservo

__all__ = ["config", "shard", "merge", "run"]


def config(models: Optional[str] = None) -> Dict[str, Any]:
    """The standard suite's configuration (a dict to edit before :func:`run`)."""
    return _vservo.suite_config(models)


def shard(cfg: Dict[str, Any], k: int, n: int) -> Dict[str, Any]:
    """Slice ``k`` of ``n`` (1-based) of the suite ``cfg``: its result."""
    return _vservo.suite_shard(cfg, k, n)


def merge(parts: List[Dict[str, Any]]) -> Dict[str, Any]:
    """Shard results merged into one (their cases in matrix order, the table's rows)."""
    return _vservo.suite_merge(parts)


def run(
    cfg: Optional[Dict[str, Any]] = None,
    *,
    shards: int = 1,
    executor: str = "local",
    out: Optional[str] = None,
    ray_address: Optional[str] = None,
) -> Dict[str, Any]:
    """Runs the suite ``cfg`` (default :func:`config`) as ``shards`` slices.

    ``executor="local"`` runs the slices one after the other in this process (each uses every
    core); ``executor="ray"`` runs each slice as a Ray task (``ray.init(address=ray_address)``
    unless Ray is already initialised), so a sweep can spread over a cluster. With ``out``, the
    merged result is written there as suite.json and suite.md, as the CLI writes them.
    """
    cfg = config() if cfg is None else cfg
    if shards < 1:
        raise ValueError(f"shards: {shards} is not >= 1")
    if executor == "local":
        parts = [shard(cfg, k, shards) for k in range(1, shards + 1)]
    elif executor == "ray":
        try:
            import ray
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("executor='ray' needs Ray: pip install 'vservo[ray]'") from e
        if not ray.is_initialized():
            ray.init(address=ray_address)
        task = ray.remote(shard)
        parts = ray.get([task.remote(cfg, k, shards) for k in range(1, shards + 1)])
    else:
        raise ValueError(f"executor: {executor!r} is not 'local' or 'ray'")
    result = merge(parts)
    if out is not None:
        _vservo.suite_write(result, out)
    return result
