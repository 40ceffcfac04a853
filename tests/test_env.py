"""The active acoustic sampling environment on the real tiny dataset: Gymnasium conformance,
determinism, the task's rules (budgets, pre-emptive sampling, collisions, the map built only
from what was seen), the paper's reward terms, the batched environment, and bad input."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from activerir.acoustics.spectrogram import log_mag, stft_mag
from activerir.env import (
    ENV_ID,
    ActiveAcousticSamplingEnv,
    ActiveAcousticSamplingVectorEnv,
    Context,
    EnvConfig,
    NearestEchoModel,
    Queries,
    encode_action,
)
from activerir.env.config import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, RewardConfig
from activerir.env.environment import PROFILE_VAR, ROOT_VAR
from activerir.env.tables import build_env_tables, camera_config
from activerir.vision.projection import MapConfig, project_cells

FWD, LEFT, RIGHT = (encode_action(m, False) for m in (MOVE_FORWARD, TURN_LEFT, TURN_RIGHT))
FWD_S, LEFT_S, RIGHT_S = (encode_action(m, True) for m in (MOVE_FORWARD, TURN_LEFT, TURN_RIGHT))


@pytest.fixture(scope="module")
def scenes(tiny_data):
    return tiny_data["train"]


@pytest.fixture(scope="module")
def tables(scenes):
    """Tables of the default geometry, shared by the environments below (building costs s)."""
    return build_env_tables(scenes, EnvConfig())


def make_env(scenes, tables, **kwargs) -> ActiveAcousticSamplingEnv:
    return ActiveAcousticSamplingEnv(scenes=scenes, profile="tiny", tables=tables, **kwargs)


def blocked_pose(scene) -> tuple[int, int]:
    """A (node, heading) with no graph edge ahead."""
    n, k = np.argwhere(np.asarray(scene.neighbors) < 0)[0]
    return int(n), int(k)


def free_pose(scene) -> tuple[int, int]:
    """A (node, heading) with an edge ahead."""
    n, k = np.argwhere(np.asarray(scene.neighbors) >= 0)[0]
    return int(n), int(k)


# ---------------------------------------------------------------------- Gymnasium conformance
def test_check_env_passes_without_warnings(tiny_root, monkeypatch):
    monkeypatch.setenv(ROOT_VAR, str(tiny_root))
    monkeypatch.setenv(PROFILE_VAR, "tiny")
    env = gym.make(ENV_ID).unwrapped
    assert isinstance(env, ActiveAcousticSamplingEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []
    env.close()
    env.close()  # idempotent


def test_seeded_episodes_repeat_exactly(scenes, tables):
    actions = np.random.default_rng(3).integers(6, size=40)

    def run(seed: int):
        env = make_env(scenes, tables, time_budget=40)
        obs, info = env.reset(seed=seed)
        out = [(obs, 0.0, info["scene_id"], info["node"], info["heading"])]
        for a in actions:
            obs, r, _, _, info = env.step(int(a))
            out.append((obs, r, info["scene_id"], info["node"], info["heading"]))
        return out

    a, b = run(11), run(11)
    for (oa, ra, *pa), (ob, rb, *pb) in zip(a, b, strict=True):
        assert ra == rb and pa == pb
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    starts = {tuple(run(s)[0][2:]) for s in range(6)}
    assert len(starts) > 1, "different seeds must draw different starts"


def test_start_pose_is_the_origin_of_the_pose_reading(scenes, tables):
    env = make_env(scenes, tables)
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs["pose"], [0, 0, 0, 1])
    n, k = free_pose(scenes[0])
    obs, info = env.reset(options={"scene_id": scenes[0].scene_id, "node": n, "heading": k})
    obs, *_ = env.step(FWD)
    # one metre straight ahead of the start, whatever the absolute heading
    np.testing.assert_allclose(obs["pose"], [1, 0, 0, 1], atol=1e-6)
    obs, *_ = env.step(LEFT)
    np.testing.assert_allclose(obs["pose"], [1, 0, 1, 0], atol=1e-6)


# ---------------------------------------------------------------------- the task's rules
def test_time_and_sample_budgets(scenes, tables):
    env = make_env(scenes, tables, time_budget=12, sample_budget=3)
    obs, info = env.reset(seed=1)
    assert obs["time_left"][0] == 1.0 and obs["samples_left"][0] == 1.0
    for t in range(1, 13):
        obs, _, terminated, truncated, info = env.step(LEFT_S)
        assert not terminated
        assert truncated == (t == 12)
        assert obs["time_left"][0] == pytest.approx((12 - t) / 12)
        assert obs["samples_left"][0] == pytest.approx(max(0, 3 - t) / 3)
        assert len(info["context"]["step"]) == min(t, 3)
        assert info["sample_ignored"] == (t > 3)
        if t > 3:  # Sample acts as Skip: no echo, no acoustic reward
            assert not obs["echo"].any()
            assert info["reward_components"]["acoustic"] == 0.0
    np.testing.assert_array_equal(info["context"]["step"], [0, 1, 2])
    with pytest.raises(RuntimeError, match="truncated after T=12"):
        env.step(FWD)
    env.reset()
    env.step(FWD)  # a new episode runs again


def test_echo_arrives_one_step_after_sample_from_the_sampled_pose(scenes, tables):
    scene = scenes[1]
    n, k = free_pose(scene)
    env = make_env(scenes, tables)
    obs, info = env.reset(options={"scene_id": scene.scene_id, "node": n, "heading": k})
    assert not obs["echo"].any()  # nothing sampled before the first step
    obs, _, _, _, info = env.step(FWD_S)  # sample at (n, k), then move
    assert info["node"] == scene.neighbors[n][k]
    expected = log_mag(stft_mag(scene.echo[n, k].astype(np.float32), scene.spec_profile)).numpy()
    np.testing.assert_allclose(obs["echo"], expected, rtol=1e-5, atol=1e-5)
    ctx = info["context"]
    np.testing.assert_array_equal(ctx["echo_index"], [4 * n + k])
    np.testing.assert_allclose(ctx["poses"], [[*scene.nodes[n], k * math.pi / 2]])
    obs, _, _, _, info = env.step(FWD)  # Skip: the echo is gone again
    assert not obs["echo"].any()
    obs, _, _, _, info = env.step(LEFT_S)
    here = 4 * info["node"] + (info["heading"] + 3) % 4  # the pose before the turn
    np.testing.assert_array_equal(info["context"]["echo_index"], [4 * n + k, here])
    expected = log_mag(stft_mag(scene.echo.reshape(-1, 2, scene.echo.shape[-1])[here]
                                .astype(np.float32), scene.spec_profile)).numpy()
    np.testing.assert_allclose(obs["echo"], expected, rtol=1e-5, atol=1e-5)


def test_collision_keeps_the_pose(scenes, tables):
    scene = scenes[0]
    n, k = blocked_pose(scene)
    env = make_env(scenes, tables)
    obs0, info0 = env.reset(options={"scene_id": scene.scene_id, "node": n, "heading": k})
    obs, _, _, _, info = env.step(FWD)
    assert info["collision"]
    assert (info["node"], info["heading"]) == (n, k)
    np.testing.assert_array_equal(info["true_pose"], info0["true_pose"])
    np.testing.assert_array_equal(obs["pose"], obs0["pose"])
    np.testing.assert_array_equal(obs["rgb"], obs0["rgb"])
    n, k = free_pose(scene)
    env.reset(options={"scene_id": scene.scene_id, "node": n, "heading": k})
    _, _, _, _, info = env.step(FWD)
    assert not info["collision"]
    # one metre in the facing direction k * 90 degrees (0: +x, counter-clockwise)
    np.testing.assert_allclose(info["true_pose"][:2] - scene.nodes[n],
                               [round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))])


def _crop_of(grid: np.ndarray, cell_ij: tuple[int, int], theta: float, size: int) -> np.ndarray:
    """Egocentric crop of a bool grid [row (y), col (x)], written independently of the env:
    pixel (r, c) is size/2 - r cells ahead and size/2 - c cells to the left."""
    half = size // 2
    ahead = (half - np.arange(size))[:, None]
    left = (half - np.arange(size))[None, :]
    fx, fy = round(math.cos(theta)), round(math.sin(theta))
    dx = ahead * fx - left * fy
    dy = ahead * fy + left * fx
    return grid[cell_ij[0] + dy, cell_ij[1] + dx]


def test_map_holds_exactly_what_the_depth_frames_showed(scenes, tables):
    """The explored map is the union of the projections of the depth frames observed so far:
    cells never in view stay unknown (projected here from the observations themselves)."""
    env = make_env(scenes, tables)
    obs, info = env.reset(seed=5)
    st = env.tables.scenes[env.tables.scene_index(info["scene_id"])]
    lay = st.layout
    cam = camera_config(st.scene)
    mcfg = MapConfig(cell=0.1, max_range=env.config.max_depth, origin=lay.origin)
    seen = np.zeros((lay.rows, lay.cols), bool)
    occupied = np.zeros_like(seen)
    size = env.config.map_size
    actions = np.random.default_rng(0).integers(6, size=25)
    for t in range(len(actions) + 1):
        occ, free = project_cells(obs["depth"][..., 0], info["true_pose"], cam, mcfg)
        for cells, target in ((occ, occupied), (free, seen), (occ, seen)):
            target[cells[:, 1], cells[:, 0]] = True
        ij = tuple(lay.cell_ij(info["true_pose"][:2]))
        theta = info["true_pose"][2]
        np.testing.assert_array_equal(obs["map"][..., 1] > 0, _crop_of(seen, ij, theta, size))
        np.testing.assert_array_equal(obs["map"][..., 0] > 0, _crop_of(occupied, ij, theta, size))
        assert info["explored_area"] == pytest.approx(seen.sum() * 0.01)
        if t == 0:  # a 90 degree camera sees nothing behind the agent
            assert not obs["map"][size // 2 + 2:, :, 1].any()
            assert seen.sum() < seen.size / 4
        if t < len(actions):
            obs, _, _, _, info = env.step(int(actions[t]))
    assert not seen.all()  # there are unseen cells, and they stayed unknown


# ---------------------------------------------------------------------- rewards
def test_novelty_is_one_on_a_first_visit(scenes, tables):
    scene = scenes[0]
    n, k = free_pose(scene)
    env = make_env(scenes, tables)
    env.reset(options={"scene_id": scene.scene_id, "node": n, "heading": k})
    novelty = []
    for a in (FWD, LEFT, LEFT, FWD):  # into a new cell, turn twice, back to the start cell
        _, r, _, _, info = env.step(a)
        novelty.append(info["reward_components"]["novelty"])
    np.testing.assert_allclose(novelty, [1.0, 1 / math.sqrt(2), 1 / math.sqrt(3),
                                         1 / math.sqrt(2)])
    assert info["visit_count"] == 2


def test_coverage_reward_is_the_relative_area_increase(scenes, tables):
    env = make_env(scenes, tables, reward={"acoustic": 0.0})
    _, info = env.reset(seed=2)
    for a in (LEFT, FWD, RIGHT, LEFT):
        prev = info["explored_area"]
        _, r, _, _, info = env.step(a)
        comp = info["reward_components"]
        assert comp["coverage"] == pytest.approx((info["explored_area"] - prev) / prev)
        assert r == pytest.approx(2e2 * comp["coverage"] + 10 * comp["novelty"])


def _query_errors_of(scene, echo_index: np.ndarray, k: int = 60) -> np.ndarray:
    """(k,) NearestEchoModel's STFT L1 on the first k evaluation queries against their
    low-noise ground truth (the reward's fixed queries), from the raw dataset."""
    prof = scene.spec_profile
    echoes = scene.echo.reshape(-1, 2, scene.echo.shape[-1])[echo_index].astype(np.float32)
    ctx = Context(poses=scene.echo_poses[echo_index], echo_mag=stft_mag(echoes, prof).numpy(),
                  rgb=scene.rgb.reshape(-1, *scene.rgb.shape[2:])[echo_index],
                  depth=scene.depth.reshape(-1, *scene.depth.shape[2:])[echo_index])
    pred = NearestEchoModel(prof).predict(ctx, Queries(scene.eval_src[:k], scene.eval_rcv[:k]))
    # the mean of the build's independent renders, from the two stored half-means
    gt = 0.5 * (scene.eval_mag_a.astype(np.float32) + scene.eval_mag_b.astype(np.float32))[:k]
    return np.abs(pred - gt).mean(axis=(1, 2, 3))


def _errors_of(scene, echo_index: np.ndarray) -> float:
    """L: the mean of :func:`_query_errors_of`."""
    return float(_query_errors_of(scene, echo_index).mean())


def test_acoustic_reward_is_the_drop_in_error(scenes, tables):
    env = make_env(scenes, tables)
    _, info = env.reset(seed=4)
    scene = next(s for s in scenes if s.scene_id == info["scene_id"])
    assert info["acoustic_error"] is None  # an empty context predicts nothing
    _, r, _, _, info = env.step(FWD_S)
    assert info["reward_components"]["acoustic"] == 0.0  # the first sample has no baseline
    prev = _errors_of(scene, info["context"]["echo_index"])
    assert info["acoustic_error"] == pytest.approx(prev, rel=1e-4)
    gains = []
    for a in (FWD_S, LEFT_S, FWD_S, FWD_S, RIGHT_S, FWD_S, LEFT, FWD_S):
        _, r, _, _, info = env.step(a)
        comp = info["reward_components"]
        if a % 2 == 0:
            assert comp["acoustic"] == 0.0
            continue
        new = _errors_of(scene, info["context"]["echo_index"])
        assert comp["acoustic"] == pytest.approx(prev - new, rel=1e-3, abs=1e-8)
        assert r == pytest.approx(2e5 * comp["acoustic"] + 2e2 * comp["coverage"]
                                  + 10 * comp["novelty"])
        gains.append(comp["acoustic"])
        prev = new
    assert len(gains) == 7


def test_a_sample_that_lowers_the_error_earns_a_positive_reward(scenes, tables):
    """Find, in the data, a first sample at (a, k) and a second one a step ahead at (b, k)
    that lowers the error, then walk exactly there: r^A must be that (positive) drop."""
    env = make_env(scenes, tables)
    for scene in scenes:
        for a, k in np.argwhere(np.asarray(scene.neighbors) >= 0):
            b = int(scene.neighbors[a, k])
            before = _errors_of(scene, np.array([a * 4 + k]))
            after = _errors_of(scene, np.array([a * 4 + k, b * 4 + k]))
            if after < before - 1e-6:
                break
        else:
            continue
        break
    else:
        pytest.fail("no sample pair lowers the error anywhere in the tiny data")
    env.reset(seed=0, options={"scene_id": scene.scene_id, "node": int(a), "heading": int(k)})
    env.step(FWD_S)  # sample at (a, k), then move to b
    _, _, _, _, info = env.step(LEFT_S)  # sample at (b, k), then turn
    assert info["context"]["echo_index"].tolist() == [a * 4 + k, b * 4 + k]
    gain = info["reward_components"]["acoustic"]
    assert gain > 0 and gain == pytest.approx(before - after, rel=1e-3)


def test_local_acoustic_reward_uses_the_query_nearest_the_sample(scenes, tables):
    env = make_env(scenes, tables, reward={"scope": "local"})
    _, info = env.reset(seed=6)
    scene = next(s for s in scenes if s.scene_id == info["scene_id"])
    rcv = scene.eval_rcv[:60]  # the reward's fixed queries
    prev, gains = None, []
    for a in (FWD_S, FWD_S, LEFT_S, FWD_S, RIGHT_S, FWD_S):
        _, _, _, _, info = env.step(a)
        ctx = info["context"]
        new = _query_errors_of(scene, ctx["echo_index"])
        if prev is not None:
            x, y, th = ctx["poses"][-1]
            d = np.round(np.hypot(rcv[:, 0] - x, rcv[:, 1] - y), 6)
            dth = np.round(np.abs(np.angle(np.exp(1j * (rcv[:, 2] - th)))), 6)
            q = np.lexsort((np.arange(60), dth, d))[0]
            assert d[q] == d.min()
            assert info["reward_components"]["acoustic"] == pytest.approx(
                prev[q] - new[q], rel=1e-3, abs=1e-8)
            gains.append(prev[q] - new[q])
        prev = new
    assert any(g != 0 for g in gains)  # the local error did change on some sample


def test_final_error_term_on_the_last_step(scenes, tables):
    env = make_env(scenes, tables, time_budget=3, reward={"final": 1.0})
    env.reset(seed=0)
    finals = [env.step(FWD_S)[4]["reward_components"]["final"] for _ in range(3)]
    assert finals[:2] == [0.0, 0.0]
    assert finals[2] == pytest.approx(-env.core.errors[0].mean())


def test_eval_error_is_the_papers_metric_for_any_prefix_of_the_context(scenes, tables):
    """EpisodeBatch.eval_error, the final error rollout, eval-agents and train-policy report:
    the model's STFT L1 on all the scene's evaluation queries against their low-noise ground
    truth, given the first k samples (k = 0: predicting silence)."""
    env = make_env(scenes, tables, time_budget=4, sample_budget=3)
    env.reset(seed=0)
    for _ in range(4):
        info = env.step(FWD_S)[4]
    scene = scenes[env.core.scene[0]]
    idx = np.asarray(info["context"]["echo_index"])
    model = env.acoustic_model
    assert len(idx) == 3
    for k in range(1, 4):
        assert env.core.eval_error(0, model, k) == pytest.approx(
            float(_query_errors_of(scene, idx[:k]).mean()), rel=1e-5)
    assert env.core.eval_error(0, model) == env.core.eval_error(0, model, 3)
    gt = 0.5 * (scene.eval_mag_a.astype(np.float32) + scene.eval_mag_b.astype(np.float32))
    assert env.core.eval_error(0, model, 0) == pytest.approx(float(np.abs(gt).mean()), rel=1e-5)
    with pytest.raises(ValueError, match="samples=4: episode 0 has 3 samples"):
        env.core.eval_error(0, model, 4)


def test_pose_noise_drifts_the_reading_reproducibly(scenes, tables):
    from activerir.env.config import PoseNoise

    noise = {"sensor_xy": 0.05, "sensor_theta": 0.02, "actuation_xy": 0.05,
             "actuation_theta": 0.02}

    def readings(seed: int, estimate: str = "reading"):
        cfg = EnvConfig(pose_noise=PoseNoise(**noise), pose_estimate=estimate,
                        reward=RewardConfig(acoustic=0.0))
        env = make_env(scenes, tables, config=cfg)
        env.reset(seed=seed)
        return np.array([env.step(LEFT)[0]["pose"] for _ in range(20)])

    def heading_error(obs: np.ndarray) -> np.ndarray:
        angle = np.arctan2(obs[:, 2], obs[:, 3])
        true = np.angle(np.exp(1j * np.arange(1, 21) * math.pi / 2))
        return np.abs(np.angle(np.exp(1j * (angle - true))))

    a, b = readings(9), readings(9)
    np.testing.assert_array_equal(a, b)
    assert heading_error(a).max() > 0.01  # the raw reading drifts away from the true heading
    np.testing.assert_allclose(a[:, :2], 0, atol=1.0)  # turning only: drift, no jump
    # the default estimate (lattice) keeps the true heading under the same noise
    assert EnvConfig().pose_estimate == "lattice"
    assert heading_error(readings(9, "lattice")).max() < 1e-5


def test_lattice_pose_estimate_removes_a_constructed_drift() -> None:
    """Dead reckoning snapped to the action lattice: readings that drift (a random walk of a
    few cm and degrees a step, 1.2 m and 40 degrees by the end) give back the true path
    exactly; one step's error past half a lattice step is not corrected."""
    from activerir.env.pose import snap_increment, wrap_angle

    rng = np.random.default_rng(0)
    moves = np.array([[1, 0, 0], [0, 1, 0], [0, 0, math.pi / 2], [0, 0, 0], [-1, 0, -math.pi / 2]])
    true = np.cumsum(moves[rng.integers(len(moves), size=300)], axis=0)
    drift = np.cumsum(rng.normal(0, [0.05, 0.05, 0.04], size=(300, 3)), axis=0)
    reading = true + drift
    assert np.abs(drift[-1, :2]).max() > 0.5  # snapping the reading itself would fail
    est = np.cumsum(snap_increment(np.diff(reading, axis=0, prepend=0)), axis=0)
    np.testing.assert_allclose(est[:, :2], true[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(est[:, 2] - true[:, 2]), 0, atol=1e-9)
    jump = snap_increment(np.array([[0.6, 0.0, 0.0]]))
    assert jump[0, 0] == 1.0  # a 0.6 m error on a standing step reads as a move


def test_env_lattice_estimate_reads_the_noiseless_pose_under_noise(scenes, tables):
    """With the report's pose and actuation noise, the raw reading drifts; the lattice
    estimate is the noiseless reading at every step (collisions included), and the renderer
    given the agent's believed sample poses equals the true-pose one only where there is no
    noise."""
    from activerir.env.config import PoseNoise
    from activerir.models.acoustic import acoustic_model_from_spec

    actions = np.random.default_rng(4).integers(6, size=60)

    def run(noise: PoseNoise, estimate: str):
        cfg = EnvConfig(time_budget=60, sample_budget=8, pose_noise=noise,
                        pose_estimate=estimate, reward=RewardConfig(acoustic=0.0))
        env = make_env(scenes, tables, config=cfg)
        env.reset(seed=5)
        poses, hits = [], 0
        for act in actions:
            obs, _, _, _, info = env.step(int(act))
            poses.append(obs["pose"])
            hits += int(info["collision"])
        return env, np.array(poses), hits

    noisy = PoseNoise(sensor_xy=0.03, sensor_theta=0.02, actuation_xy=0.05,
                      actuation_theta=0.035)
    clean_env, clean, hits = run(PoseNoise(), "reading")
    _, raw, _ = run(noisy, "reading")
    lat_env, lat, _ = run(noisy, "lattice")
    assert hits > 0 and np.abs(raw - clean).max() > 0.05
    np.testing.assert_allclose(lat, clean, atol=1e-6)
    model = acoustic_model_from_spec("nearest", scenes[0].spec_profile)
    core = clean_env.core
    assert core.eval_error(0, model, poses="reading") == core.eval_error(0, model)
    raw_env = run(noisy, "reading")[0]
    diff = raw_env.core.believed_poses(0) - lat_env.core.believed_poses(0)
    assert np.abs(diff).max() > 0.01  # the raw estimate misplaces the samples
    with pytest.raises(ValueError, match="poses="):
        core.eval_error(0, model, poses="noisy")
    with pytest.raises(ValueError, match="pose_estimate"):
        EnvConfig(pose_estimate="gps")
    with pytest.raises(ValueError, match="noise parts"):
        PoseNoise.default_noisy("wheels")
    sensor = PoseNoise.default_noisy("sensor")
    assert sensor.sensor_xy > 0 and sensor.actuation_xy == 0 == sensor.actuation_theta


# ---------------------------------------------------------------------- the batched environment
def test_vector_env_matches_single_envs_step_for_step(scenes, tables):
    b, seeds, steps = 3, [7, 8, 9], 40
    venv = ActiveAcousticSamplingVectorEnv(b, scenes=scenes, profile="tiny", tables=tables,
                                           time_budget=15, sample_budget=5)
    envs = [make_env(scenes, tables, time_budget=15, sample_budget=5) for _ in range(b)]
    vobs, vinfo = venv.reset(seed=seeds)
    singles = [e.reset(seed=s) for e, s in zip(envs, seeds, strict=True)]
    actions = np.random.default_rng(1).integers(6, size=(steps, b))
    needs_reset = np.zeros(b, bool)
    resets = 0
    for t in range(steps + 1):
        for i, (obs, info) in enumerate(singles):
            for k in obs:
                np.testing.assert_array_equal(vobs[k][i], obs[k], err_msg=f"{k} env {i} t {t}")
            assert vinfo["scene_id"][i] == info["scene_id"]
            assert vinfo["explored_area"][i] == pytest.approx(info["explored_area"])
            np.testing.assert_array_equal(vinfo["context_echo_index"][i][
                : vinfo["context_count"][i]], info["context"]["echo_index"])
        if t == steps:
            break
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions[t])
        for i, env in enumerate(envs):
            if needs_reset[i]:  # next-step autoreset: the action is ignored
                singles[i] = env.reset()
                assert vrew[i] == 0.0 and not vtrunc[i]
                resets += 1
                continue
            obs, r, term, trunc, info = env.step(int(actions[t, i]))
            singles[i] = (obs, info)
            assert vrew[i] == pytest.approx(r, rel=1e-12)
            assert (vterm[i], vtrunc[i]) == (term, trunc)
            assert vinfo["collision"][i] == info["collision"]
            for c, v in info["reward_components"].items():
                assert vinfo["reward_components"][c][i] == pytest.approx(v, rel=1e-12)
        needs_reset = vtrunc.copy()
    assert resets == 2 * b


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("action", [6, -1, 1.5, "forward", np.array([1, 2])])
def test_action_outside_the_space_is_refused(scenes, tables, action):
    env = make_env(scenes, tables)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space") as exc:
        env.step(action)
    assert repr(action) in str(exc.value)


def test_vector_env_refuses_bad_actions(scenes, tables):
    venv = ActiveAcousticSamplingVectorEnv(2, scenes=scenes, profile="tiny", tables=tables)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.array([0, 0]))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space"):
        venv.step(np.array([0, 7]))
    with pytest.raises(ValueError, match="outside the action space"):
        venv.step(np.array([0]))


def test_step_before_reset_is_an_error(scenes, tables):
    env = make_env(scenes, tables)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(0)


def test_unknown_scene_id_lists_the_available_ones(scenes, tables):
    env = make_env(scenes, tables)
    with pytest.raises(ValueError, match="no-such-scene") as exc:
        env.reset(options={"scene_id": "no-such-scene"})
    for s in scenes:
        assert s.scene_id in str(exc.value)
    with pytest.raises(ValueError, match="node=9999"):
        env.reset(options={"scene_id": scenes[0].scene_id, "node": 9999})


def test_dataset_profile_mismatch_names_both(scenes):
    with pytest.raises(ValueError, match="'tiny'.*'cpu'"):
        ActiveAcousticSamplingEnv(scenes=scenes, profile="cpu")


def test_tables_of_another_geometry_are_refused(scenes, tables):
    with pytest.raises(ValueError, match="map_size: tables 64, config 32"):
        make_env(scenes, tables, map_size=32)


# ---------------------------------------------------------------------- rendering
def test_render_rgb_array_shows_the_episode(scenes, tables):
    env = make_env(scenes, tables, render_mode="rgb_array")
    env.reset(seed=3)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] >= 64 and first.shape[1] > 64
    for a in (FWD_S, LEFT, FWD_S, FWD, RIGHT_S):
        env.step(a)
    later = env.render()
    assert later.shape == first.shape
    assert (later != first).any(axis=2).sum() > 50  # map, path and samples moved on
    assert (later == np.array([220, 30, 40], np.uint8)).all(axis=2).any()  # sample markers
    assert make_env(scenes, tables).render() is None
    with pytest.raises(ValueError, match="render_mode 'human'"):
        make_env(scenes, tables, render_mode="human")
