"""What a policy checkpoint carries so that training continues exactly, and the checks that
refuse a checkpoint of another run's kind.

A resumable checkpoint holds, besides weights and optimizer state, one state per DD-PPO rank:
its RNG states (torch, numpy, Python and the rollout's action generator), its environments'
episodes (mid-episode: map grids, visit counts, contexts, sub-environment generators), the GRU
state and the autoreset flags. Restored, a run continues to the same parameters as one that
was never interrupted (``tests/test_policy.py``). Checkpoints load with ``weights_only``, so
numpy arrays are stored as tensors (:func:`pack`) and restored by :func:`unpack`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

#: run settings a resumed run must share with its checkpoint, and what each is called
RESUME_KEYS = {"preset": "policy preset", "reward": "reward", "imitate": "teacher",
               "num_envs": "environments per process",
               "renderer": "reward renderer (its weights' digest; unrecorded before 2026-12-24)"}


def pack(obj: Any) -> Any:
    """``obj`` with every numpy array replaced by a checkpoint-safe tensor record."""
    if isinstance(obj, np.ndarray):
        if obj.dtype == np.uint32:  # torch stores no uint32: keep the bits as int32
            return {"__ndarray__": torch.from_numpy(obj.view(np.int32).copy()),
                    "dtype": "uint32"}
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(obj).copy()),
                "dtype": str(obj.dtype)}
    if isinstance(obj, dict):
        return {k: pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(pack(v) for v in obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def unpack(obj: Any) -> Any:
    """Inverse of :func:`pack`."""
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            a = obj["__ndarray__"].numpy()
            return a.view(np.uint32) if obj["dtype"] == "uint32" else a.astype(obj["dtype"])
        return {k: unpack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(unpack(v) for v in obj)
    return obj


def observation_signature(env_config: dict[str, Any], input_space: dict[str, Any]
                          ) -> dict[str, Any]:
    """What the policy observes: the environment settings that shape its observations and
    the policy's input shapes (JSON-able, compared on resume)."""
    keys = ("image_size", "map_size", "map_cell", "max_depth", "obstacle_heights",
            "time_budget", "sample_budget", "pose_noise", "pose_estimate")
    sig: dict[str, Any] = {k: env_config[k] for k in keys if k in env_config}
    sig["inputs"] = {k: [list(shape), str(dtype)] for k, (shape, dtype) in input_space.items()}
    return _without_moot_estimate(_jsonable(sig))


def _without_moot_estimate(sig: dict[str, Any] | None) -> dict[str, Any] | None:
    """``sig`` without its pose estimate where there is no pose noise (the estimate is then
    the reading, whatever it is called; checkpoints before 2026-12-24 recorded it anyway)."""
    if not sig or "pose_estimate" not in sig:
        return sig
    noise = sig.get("pose_noise")
    if isinstance(noise, dict) and any(noise.values()):
        return sig
    return {k: v for k, v in sig.items() if k != "pose_estimate"}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def check_resume(path: str, saved: dict[str, Any], run: dict[str, Any]) -> None:
    """ValueError naming both sides when checkpoint ``path``'s run settings (``saved``: the
    ``extra["run"]`` of the checkpoint) differ from this run's (``run``) in the policy preset,
    the reward (its name, its config and the digest of the renderer's weights: ``default``
    names whatever is committed), the teacher, the number of environments, or the observation
    space."""
    problems = []
    for key, what in RESUME_KEYS.items():
        if saved.get(key) != run.get(key):
            problems.append(f"{what}: checkpoint {saved.get(key)!r}, this run {run.get(key)!r}")
    if saved.get("reward_config") != run.get("reward_config"):
        problems.append(f"reward config: checkpoint {saved.get('reward_config')}, this run "
                        f"{run.get('reward_config')}")
    so, ro = (_without_moot_estimate(s.get("observation")) for s in (saved, run))
    if so != ro:
        diff = sorted(k for k in set(so or {}) | set(ro or {})
                      if (so or {}).get(k) != (ro or {}).get(k))
        problems.append("observation space: " + "; ".join(
            f"{k}: checkpoint {(so or {}).get(k)!r}, this run {(ro or {}).get(k)!r}"
            for k in diff))
    if problems:
        raise ValueError(f"{path}: cannot resume this run from it ({' | '.join(problems)}); "
                         "resume with the checkpoint's settings, or start a new run (a new "
                         "--out, optionally --init-from for its weights)")


__all__ = ["check_resume", "observation_signature", "pack", "unpack"]
