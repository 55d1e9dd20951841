"""vservo.gym: Gymnasium's own checker, reproducible resets, the IBVS law as a policy reaching
the goal and a random policy not."""

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env

import vservo.gym


def run_episode(env, policy, seed, max_steps=900):
    obs, info = env.reset(seed=seed)
    total = 0.0
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(env, obs))
        total += reward
        if terminated or truncated:
            break
    return total, info


def test_the_environment_passes_gymnasiums_checker():
    env = gymnasium.make(vservo.gym.ENV_ID, seconds=2.0)
    check_env(env.unwrapped, skip_render_check=True)
    env = gymnasium.make(vservo.gym.ENV_ID, seconds=1.0, image=True, render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=1)
    assert obs["image"].shape == env.observation_space["image"].shape
    assert env.render().dtype == np.uint8


def test_a_seed_fixes_the_episode():
    env = vservo.gym.ServoEnv(seconds=1.0)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["q"], c["q"])


def test_the_law_reaches_the_goal_and_a_random_policy_does_not():
    env = vservo.gym.ServoEnv(seconds=20.0)
    law = lambda env, obs: env.law_action()  # noqa: E731
    for seed in (0, 1, 2):
        total, info = run_episode(env, law, seed)
        assert info["converged"], info
        assert info["true_error_px"] < 2.0, info
        # the bonus (+10) pays for the error on the way in (about -9 to -11 here)
        assert total > -2.0
    rng = np.random.default_rng(0)
    rand = lambda env, obs: rng.uniform(env.action_space.low, env.action_space.high)  # noqa: E731
    for seed in (0, 1, 2):
        total, info = run_episode(env, rand, seed, max_steps=300)
        assert not info["converged"], info
        assert total < -20.0


def test_twist_actions():
    env = vservo.gym.ServoEnv(seconds=20.0, action="twist")
    assert env.action_space.shape == (6,)
    _, info = run_episode(env, lambda env, obs: env.law_action(), 0)
    assert info["converged"], info


def test_the_learned_detector_drives_the_environment():
    env = vservo.gym.ServoEnv(detector="small-detr", seconds=0.2)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.law_action())
    assert env.observation_space.contains(obs)


def test_gymnasium_imports_the_module_named_in_the_id():
    env = gymnasium.make("vservo.gym:vservo/Servo-v0", seconds=0.2)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_normalized_actions():
    import warnings

    env = vservo.gym.ServoEnv(seconds=20.0, normalize=True)
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not any("normalized" in str(w.message) for w in caught), [str(w.message) for w in caught]
    plain = vservo.gym.ServoEnv(seconds=20.0)
    plain.reset(seed=0)
    env.reset(seed=0)
    a, b = plain.law_action(), env.law_action()
    assert np.allclose(b * plain.action_space.high, a) and np.all(np.abs(b) <= 1.0)
    # the law through the scaling is the same episode as the plain one
    t1, i1 = run_episode(env, lambda env, obs: env.law_action(), 0)
    t0, i0 = run_episode(plain, lambda env, obs: env.law_action(), 0)
    assert i1["converged"] and abs(t1 - t0) < 1e-6 * max(1.0, abs(t0)), (t0, t1)
