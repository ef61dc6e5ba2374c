"""The two-agent problem: rewards by hand, and the batched torch rollout against the numpy
reference episode and against the in-process simulator."""

import numpy as np
import pytest

from rlorca.policy import Policy, num_params
from rlorca.training.episodes import Episodes, sample_episodes
from rlorca.training.problem import PairEpisode, ProblemParams, RewardParams

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # two cores shared with other jobs: OpenMP threads would spin

from rlorca.training.rollout import rollout  # noqa: E402

PROBLEM = ProblemParams()
ZERO = np.zeros((2, 2))  # normalised action: straight wheels, no acceleration


def play(episode: PairEpisode, policy=None) -> PairEpisode:
    while not episode.time_up:
        episode.step(ZERO if policy is None else policy(episode.observations()))
    return episode


def test_standing_still_costs_one_per_step():
    starts = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0]])
    goals = np.array([[4.0, 0.0], [4.0, 3.0]])
    ep = play(PairEpisode(starts, goals, ProblemParams(episode_time=2.0)))
    np.testing.assert_allclose(ep.returns, [-40.0, -40.0])  # 40 steps of -|p - g| / |p0 - g| = -1
    assert not ep.arrived.any() and not ep.collided


def test_cruising_to_the_goal_by_hand():
    # 1 m/s straight at a goal 2.01 m away: 5 cm a step, arrival (within 0.25 m) on step 36.
    starts = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 4.0, np.pi, 0.0]])
    goals = np.array([[2.01, 0.0], [-3.0, 4.0]])
    ep = play(PairEpisode(starts, goals, ProblemParams(episode_time=3.0)))
    k = np.arange(1, 37)
    want = np.sum(-(2.01 - 0.05 * k) / 2.01) + RewardParams().arrival
    assert ep.arrival_step[0] == 36
    assert ep.returns[0] == pytest.approx(want, abs=1e-9)
    # parked: it braked to rest at once (1 m/s at 2 m/s^2 takes 0.5 s) and stayed
    assert ep.states[0, 3] == 0.0
    assert ep.states[0, 0] == pytest.approx(1.80 + 0.25, abs=1e-9)


def test_head_on_collision_freezes_both_and_keeps_charging():
    # 2.05 m apart closing at 2 m/s: the gap is 2.05 - 0.1 k, below 0.5 m on step 16.
    starts = np.array([[0.0, 0.0, 0.0, 1.0], [2.05, 0.0, np.pi, 1.0]])
    goals = np.array([[4.0, 0.0], [-1.95, 0.0]])
    ep = play(PairEpisode(starts, goals, ProblemParams(episode_time=2.0)))
    assert ep.collided and ep.frozen.all() and not ep.arrived.any()
    d = 4.0 - 0.05 * np.minimum(np.arange(1, 41), 16)  # frozen after step 16
    want = np.sum(-d / 4.0) + RewardParams().collision
    np.testing.assert_allclose(ep.returns, [want, want], atol=1e-9)
    np.testing.assert_allclose(ep.states[:, 3], 0.0)
    assert np.linalg.norm(ep.states[0, :2] - ep.states[1, :2]) == pytest.approx(0.45, abs=1e-9)


def test_collision_is_never_cheaper_than_standing_off():
    # The same head-on pair, but standing still instead of crashing, is better for both.
    starts = np.array([[0.0, 0.0, 0.0, 0.0], [2.05, 0.0, np.pi, 0.0]])
    goals = np.array([[4.0, 0.0], [-1.95, 0.0]])
    crash = play(PairEpisode(starts * [1, 1, 1, 0] + [0, 0, 0, 1], goals, ProblemParams(episode_time=2.0)))
    stand = play(PairEpisode(starts, goals, ProblemParams(episode_time=2.0)))
    assert (stand.returns > crash.returns).all()


def random_policies(rng, n, scale=0.5):
    return rng.normal(size=(n, num_params())) * scale


@pytest.mark.parametrize("dynamics, seconds", [("bicycle", 6.0), ("unicycle", 6.0), ("double-integrator", 2.0)])
def test_rollout_matches_reference_episodes(dynamics, seconds):
    """The batched rollout and the numpy episode, for every robot model (the bicycle through
    its torch twin, the others through their own numpy step on the rollout's memory). The
    double integrator over 2 s: its heading, the direction of motion, is ill-conditioned near
    standstill (a random policy stops and turns often), and the last-bit differences of the
    batched network grow past 1e-9 after about 50 steps, in the two implementations alike."""
    rng = np.random.default_rng(0)
    problem = ProblemParams(episode_time=seconds, dynamics=dynamics)
    drawn = sample_episodes(rng, 16)
    # plus one episode where agent 0 arrives whatever it does: 0.3 m short, driving at it
    close = Episodes(np.array([[[0.0, 0.0, 0.0, 1.0], [0.0, 3.0, 0.0, 0.0]]]), np.array([[[0.3, 0.0], [3.0, 3.0]]]),
                     np.zeros(1, dtype=np.int8))
    episodes = Episodes(*(np.concatenate([a, b]) for a, b in zip(drawn, close)))
    thetas = random_policies(rng, 2)
    out = rollout(thetas, episodes, problem, dtype=torch.float64)
    assert out.collided.any() and out.arrived.any() and (~out.arrived).any()  # all branches met
    for p in range(2):
        policy = Policy.from_flat(thetas[p], problem.obs_scale, problem.goal_clip)
        for e in range(len(episodes)):
            ep = play(PairEpisode(episodes.starts[e], episodes.goals[e], problem), policy)
            np.testing.assert_allclose(out.returns[p, e], ep.returns, atol=1e-9)
            np.testing.assert_array_equal(out.arrival_step[p, e], ep.arrival_step)
            assert out.collided[p, e] == ep.collided
            assert out.min_gap[p, e] == pytest.approx(ep.min_gap, abs=1e-9)


def test_early_retirement_changes_nothing():
    # Without `record`, settled episodes leave the batch early; with it, every step is played.
    rng = np.random.default_rng(1)
    episodes = sample_episodes(rng, 12)
    thetas = random_policies(rng, 3)
    problem = ProblemParams(episode_time=8.0, reward=RewardParams(arrival=10.0, collision=-50.0))
    fast = rollout(thetas, episodes, problem)
    full = rollout(thetas, episodes, problem, record=True)
    np.testing.assert_allclose(fast.returns, full.returns, atol=1e-9)
    np.testing.assert_array_equal(fast.arrival_step, full.arrival_step)
    np.testing.assert_array_equal(fast.collided, full.collided)
    assert full.trajectory.shape == (problem.steps + 1, 3, 12, 2, 4)


def test_rollout_matches_the_simulator_with_method_rl():
    """Until a contact, training plays what `rlorca.simulator` plays for two agents with the
    policy alone (method `rl`): same clipping, same braking after arrival."""
    from rlorca.decision import DecisionParams
    from rlorca.scenarios import Scenario
    from rlorca.simulator import Simulator

    rng = np.random.default_rng(2)
    problem = ProblemParams(episode_time=5.0)
    episodes = sample_episodes(rng, 8)
    theta = random_policies(rng, 1, scale=0.3)
    policy = Policy.from_flat(theta[0], problem.obs_scale, problem.goal_clip)
    out = rollout(theta, episodes, problem, record=True)
    compared = 0
    for e in np.flatnonzero(~out.collided[0]):
        scenario = Scenario("pair", episodes.starts[e], episodes.goals[e], problem.episode_time, 0.0, 0)
        # Training plays no symmetry-breaking nudge (rlorca.nudge): the simulator without it.
        sim = Simulator(scenario, policy=policy, method="rl", params=DecisionParams(nudge=0.0))
        while not sim.finished:
            sim.step()
            np.testing.assert_allclose(sim.states, out.trajectory[sim.tick, 0, e], atol=1e-9)
        compared += 1
    assert compared >= 4


def test_far_agents_see_the_absent_neighbour():
    episodes = Episodes(
        np.array([[[0.0, 0.0, 0.0, 0.0], [0.0, 8.0, 0.0, 0.0]]]), np.array([[[3.0, 0.0], [3.0, 8.0]]]),
        np.zeros(1, dtype=np.int8),
    )
    ep = PairEpisode(episodes.starts[0], episodes.goals[0])
    obs = ep.observations()
    np.testing.assert_allclose(obs[:, 4:], [[-5.0, 0.0, 0.0, 0.0]] * 2)


def test_evaluate_uses_the_policys_own_input_scaling():
    from rlorca.training.rollout import evaluate

    rng = np.random.default_rng(4)
    episodes = sample_episodes(rng, 3)
    problem = ProblemParams(episode_time=2.0)
    policy = Policy.from_flat(rng.normal(size=num_params()) * 0.5, np.full(8, 2.0), 1.5)
    out = evaluate(policy, episodes, problem)
    for e in range(3):
        ep = play(PairEpisode(episodes.starts[e], episodes.goals[e], problem), policy)
        np.testing.assert_allclose(out.returns[0, e], ep.returns, atol=1e-9)
