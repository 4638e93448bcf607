"""The box-pushing Dec-POMDP (Examples 4.1-4.3): PettingZoo API, seeding and every rule."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from rl.envs.box_pushing import CELL_VALUES, BoxPushingEnv

UP, DOWN, LEFT, RIGHT = range(4)
R1, R2 = "robot_1", "robot_2"


def place(env, r1, r2, small=None, big=None):
    """Put the entities where a test wants them (after reset)."""
    env.reset(seed=0)
    env.robots = np.array([r1, r2], dtype=np.int64)
    env.small = None if small is None else np.array(small, dtype=np.int64)
    env.big = None if big is None else np.array(big, dtype=np.int64)
    return env


def step(env, a1, a2):
    return env.step({R1: a1, R2: a2})


@pytest.mark.parametrize("reward", ["global", "local"])
@pytest.mark.parametrize("communication", [False, True])
def test_parallel_api(reward, communication):
    parallel_api_test(BoxPushingEnv(reward=reward, communication=communication), num_cycles=300)


def test_seeded_resets_repeat():
    a, b = BoxPushingEnv(), BoxPushingEnv()
    for seed in range(5):
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        assert np.array_equal(a.state(), b.state())
        assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    states = {tuple(a.reset(seed=s)[0][R1]) + tuple(a.state()) for s in range(30)}
    assert len(states) > 20
    c, d = BoxPushingEnv(seed=7), BoxPushingEnv(seed=7)
    assert np.array_equal(c.reset()[0][R1], d.reset()[0][R1]) and np.array_equal(
        c.state(), d.state()
    )
    # the same seed gives the same episode under the same actions
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 4, (15, 2))
    for env in (c, d):
        env.reset(seed=3)
    for a1, a2 in acts:
        out_c, out_d = step(c, a1, a2), step(d, a1, a2)
        assert out_c[1] == out_d[1] and np.array_equal(c.state(), d.state())


def test_initial_states_obey_the_report_constraints():
    env = BoxPushingEnv()
    g = tuple(env.goal)
    assert g == (5, 3)
    for seed in range(300):
        env.reset(seed=seed)
        s = env.state()
        r1, r2, small, big = map(tuple, s.reshape(4, 2))
        big2 = (big[0], big[1] + 1)
        assert small != g and big != g and big2 != g
        assert small[0] > 1 and big[0] > 1  # not in the left-most column
        assert 1 <= big[1] <= 4
        occupied = [r1, r2, small, big, big2]
        assert len(set(occupied)) == 5
        assert all(1 <= c <= 5 for cell in occupied for c in cell)


def test_off_grid_moves_stay():
    env = place(BoxPushingEnv(), (1, 1), (5, 5), small=(3, 3), big=(4, 1))
    step(env, UP, DOWN)
    assert env.robots.tolist() == [[1, 1], [5, 5]]
    step(env, LEFT, RIGHT)
    assert env.robots.tolist() == [[1, 1], [5, 5]]
    step(env, DOWN, UP)  # down increases y: (1,1) is the top-left cell
    assert env.robots.tolist() == [[1, 2], [5, 4]]


def test_small_box_push_and_delivery_global_reward():
    env = place(BoxPushingEnv(), (3, 3), (1, 5), small=(4, 3), big=(2, 1))
    obs, rew, term, trunc, info = step(env, RIGHT, UP)
    assert env.robots[0].tolist() == [4, 3]
    assert env.small is None  # delivered on G = (5, 3) and taken off the grid
    assert rew == {R1: 40.0, R2: 40.0}
    assert info[R1]["small_delivered"] and info[R1]["pushed_small"] and not info[R2]["pushed_small"]
    assert not term[R1] and not trunc[R1]


def test_local_reward_follows_the_report_test():
    env = place(BoxPushingEnv(reward="local"), (2, 3), (1, 5), small=(3, 3), big=(2, 1))
    _, rew, *_ = step(env, RIGHT, UP)  # box (3,3) -> (4,3): closer to G, robot 1 where it was
    assert rew == {R1: 0.8, R2: -1.0}
    _, rew, *_ = step(env, RIGHT, UP)  # delivered: the local reward has no 40, still 0.8
    assert rew == {R1: 0.8, R2: -1.0} and env.small is None
    env = place(BoxPushingEnv(reward="local"), (4, 3), (1, 5), small=(3, 3), big=(2, 1))
    _, rew, *_ = step(env, LEFT, UP)  # pushed away from the goal: no 0.8
    assert env.small.tolist() == [2, 3] and rew[R1] == -1.0


def test_small_box_blocked_by_wall_big_box_or_robot():
    env = place(BoxPushingEnv(), (4, 1), (1, 5), small=(5, 1), big=(2, 3))
    step(env, RIGHT, UP)  # the box would leave the grid
    assert env.robots[0].tolist() == [4, 1] and env.small.tolist() == [5, 1]
    env = place(BoxPushingEnv(), (4, 3), (1, 5), small=(3, 3), big=(2, 3))
    step(env, LEFT, UP)  # beyond is the big box
    assert env.robots[0].tolist() == [4, 3] and env.small.tolist() == [3, 3]
    env = place(BoxPushingEnv(), (4, 3), (2, 3), small=(3, 3), big=(4, 1))
    step(env, LEFT, UP)  # beyond is robot 2's cell
    assert env.robots[0].tolist() == [4, 3] and env.small.tolist() == [3, 3]
    env = place(BoxPushingEnv(), (2, 3), (4, 3), small=(3, 3), big=(4, 1))
    step(env, RIGHT, LEFT)  # pushed from both sides
    assert env.robots.tolist() == [[2, 3], [4, 3]] and env.small.tolist() == [3, 3]


def test_big_box_needs_both_robots_from_the_same_side():
    big = (3, 2)  # covers (3,2) and (3,3)
    env = place(BoxPushingEnv(), (2, 2), (1, 5), small=(5, 5), big=big)
    step(env, RIGHT, UP)  # one robot alone cannot move it
    assert env.big.tolist() == [3, 2] and env.robots[0].tolist() == [2, 2]
    env = place(BoxPushingEnv(), (3, 1), (3, 4), small=(5, 5), big=big)
    step(env, DOWN, UP)  # from above and below: nothing moves
    assert env.big.tolist() == [3, 2] and env.robots.tolist() == [[3, 1], [3, 4]]
    env = place(BoxPushingEnv(), (2, 2), (2, 3), small=(5, 5), big=big)
    _, rew, *_ = step(env, RIGHT, LEFT)  # beside it but not the same direction
    assert env.big.tolist() == [3, 2]
    env = place(BoxPushingEnv(), (2, 3), (2, 2), small=(5, 5), big=big)
    _, rew, *_ = step(env, RIGHT, RIGHT)
    assert env.big.tolist() == [4, 2] and env.robots.tolist() == [[3, 3], [3, 2]]
    assert rew == {R1: -1.0, R2: -1.0}
    env = place(BoxPushingEnv(), (2, 2), (2, 3), small=(4, 3), big=big)
    step(env, RIGHT, RIGHT)  # the small box is in the way
    assert env.big.tolist() == [3, 2] and env.robots.tolist() == [[2, 2], [2, 3]]


@pytest.mark.parametrize("reward", ["global", "local"])
def test_big_box_delivery_pays_100_to_both_and_both_deliveries_terminate(reward):
    env = place(BoxPushingEnv(reward=reward), (3, 3), (3, 4), small=None, big=(4, 3))
    _, rew, term, trunc, info = step(env, RIGHT, RIGHT)
    assert rew == {R1: 100.0, R2: 100.0} and env.big is None
    assert term == {R1: True, R2: True} and not any(trunc.values()) and env.agents == []
    assert info[R2]["big_delivered"]
    with pytest.raises(RuntimeError, match="reset"):
        step(env, UP, UP)


def test_collision_and_priority():
    env = place(BoxPushingEnv(), (2, 2), (4, 2), small=(5, 5), big=(2, 4))
    _, rew, _, _, info = step(env, RIGHT, LEFT)  # both into (3,2)
    assert env.robots.tolist() == [[3, 2], [3, 2]] and rew == {R1: -5.0, R2: -5.0}
    assert info[R1]["collision"]
    env = place(BoxPushingEnv(), (2, 2), (3, 2), small=(5, 5), big=(2, 4))
    step(env, RIGHT, LEFT)  # swapping cells is not a shared cell
    assert env.robots.tolist() == [[3, 2], [2, 2]]
    # the small box on the goal outranks a collision in the same step (the printed order)
    env = place(BoxPushingEnv(), (3, 3), (3, 3), small=(4, 3), big=(2, 1))
    _, rew, *_ = step(env, RIGHT, RIGHT)  # sharing a cell, both push the box onto G
    assert env.robots.tolist() == [[4, 3], [4, 3]] and rew[R1] == 40.0


def test_truncation_after_fifteen_steps():
    env = BoxPushingEnv(seed=1)
    env.reset()
    env.robots = np.array([[1, 1], [1, 5]])
    for t in range(15):
        _, _, term, trunc, _ = step(env, UP, DOWN)  # both push against the wall
        assert trunc[R1] == (t == 14) and not term[R1]
    assert env.agents == []


def test_observations_of_the_four_cells():
    env = place(BoxPushingEnv(), (3, 3), (3, 2), small=(4, 3), big=(2, 3))
    obs = env._observe()
    # up: robot 2; down: nothing; left: the big box's top half; right: the small box
    assert [CELL_VALUES[v] for v in obs[R1]] == ["robot", "nothing", "BB", "B"]
    # robot 2 at (3,2): left of it is (2,2), nothing; down is robot 1
    assert [CELL_VALUES[v] for v in obs[R2]] == ["nothing", "robot", "nothing", "nothing"]
    env = place(BoxPushingEnv(), (3, 4), (1, 1), small=(5, 5), big=(2, 3))  # beside the bottom half
    assert [CELL_VALUES[v] for v in env._observe()[R1]] == ["nothing", "nothing", "BB", "nothing"]
    env.robots[0] = (3, 5)
    assert [CELL_VALUES[v] for v in env._observe()[R1]] == ["nothing", "wall", "nothing", "nothing"]


def test_communication_adds_the_other_robot():
    env = place(BoxPushingEnv(communication=True), (3, 3), (5, 1), small=(4, 3), big=(2, 3))
    obs = env._observe()
    assert env.observation_space(R1).shape == (10,)
    assert np.array_equal(obs[R1][4:8], env._cells(1)) and np.array_equal(
        obs[R2][4:8], env._cells(0)
    )
    assert (obs[R1][8:] - 4).tolist() == [2, -2] and (obs[R2][8:] - 4).tolist() == [-2, 2]
    assert all(env.observation_space(a).contains(obs[a]) for a in obs)


def test_random_play_keeps_the_board_consistent():
    env = BoxPushingEnv(reward="local", seed=5)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.reset()
        while env.agents:
            obs, *_ = step(env, *rng.integers(0, 4, 2))
            boxes = env._big_cells() + ([] if env.small is None else [tuple(env.small)])
            assert len(set(boxes)) == len(boxes)
            for r in env.robots:
                assert tuple(r) not in boxes and 1 <= r.min() and r.max() <= 5
            assert all(env.observation_space(a).contains(obs[a]) for a in obs)


def test_render_and_arguments():
    env = BoxPushingEnv(render_mode="ansi")
    place(env, (1, 1), (1, 1), small=(2, 1), big=(3, 1))
    lines = env.render().splitlines()
    assert lines[0] == "* b B . ." and lines[1] == ". . B . ." and lines[2] == ". . . . G"
    assert BoxPushingEnv().render() is None
    with pytest.raises(ValueError, match="reward"):
        BoxPushingEnv(reward="shared")
    with pytest.raises(ValueError, match="render_mode"):
        BoxPushingEnv(render_mode="rgb")
    with pytest.raises(ValueError, match="left-most"):
        BoxPushingEnv(goal=(1, 3))
    env = BoxPushingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        step(env, 4, 0)
    with pytest.raises(ValueError, match="missing"):
        env.step({R1: 0})


CRAFTED = [  # (r1, r2, small, big): pushes, joint pushes, shared cells, blocked boxes
    ((3, 3), (1, 5), (4, 3), (2, 1)),
    ((2, 3), (2, 2), (5, 5), (3, 2)),
    ((2, 2), (2, 3), (4, 3), (3, 2)),
    ((3, 3), (3, 3), (4, 3), (2, 1)),
    ((2, 3), (4, 3), (3, 3), (4, 1)),
    ((4, 3), (2, 3), (3, 3), (4, 1)),
    ((3, 3), (3, 4), None, (4, 3)),
    ((4, 1), (1, 5), (5, 1), (2, 3)),
    ((3, 1), (3, 4), (5, 5), (3, 2)),
]


@pytest.mark.parametrize("reward", ["global", "local"])
@pytest.mark.parametrize("communication", [False, True])
def test_batch_equals_the_pettingzoo_env_step_for_step(reward, communication):
    from rl.envs.box_pushing import BoxPushingBatch

    E = 48
    batch = BoxPushingBatch(E, reward=reward, communication=communication)
    rng = np.random.default_rng(1)
    for round_ in range(4):
        seeds = np.arange(E) + 1000 * round_
        batch.reset(seeds)
        envs = [BoxPushingEnv(reward=reward, communication=communication) for _ in range(E)]
        for e, env in enumerate(envs):
            env.reset(seed=int(seeds[e]))
            if e < len(CRAFTED) and round_ == 0:
                r1, r2, small, big = CRAFTED[e]
                place(env, r1, r2, small=small, big=big)
                batch.load(e, env)
        obs = batch.observe()
        for e, env in enumerate(envs):
            want = env._observe()
            assert np.array_equal(obs[e], np.stack([want[R1], want[R2]]))
        for _ in range(16):
            acts = rng.integers(0, 4, (E, 2))
            if round_ == 0:  # the crafted boards take the moves that push their boxes
                acts[: len(CRAFTED)] = [
                    [RIGHT, UP], [RIGHT, RIGHT], [RIGHT, RIGHT], [RIGHT, RIGHT], [RIGHT, LEFT],
                    [LEFT, RIGHT], [RIGHT, RIGHT], [RIGHT, UP], [DOWN, UP],
                ]  # fmt: skip
            obs, rew, term, trunc, info = batch.step(acts)
            for e, env in enumerate(envs):
                if not env.agents:
                    assert not info["live"][e] and rew[e].tolist() == [0.0, 0.0]
                    continue
                o, r, te, tr, inf = env.step({R1: acts[e, 0], R2: acts[e, 1]})
                assert np.array_equal(obs[e], np.stack([o[R1], o[R2]])), (round_, e)
                assert rew[e].tolist() == [r[R1], r[R2]], (round_, e)
                assert (term[e], trunc[e]) == (te[R1], tr[R1])
                assert np.array_equal(env.robots, batch.robots[e])
                assert info["pushed_small"][e].tolist() == [
                    inf[R1]["pushed_small"],
                    inf[R2]["pushed_small"],
                ]
                assert info["collision"][e] == inf[R1]["collision"]
        assert not batch.live.any()


def test_features_are_one_hot_per_observation_component():
    from rl.envs.box_pushing import BoxPushingBatch

    batch = BoxPushingBatch(3, communication=True)
    obs = batch.reset([0, 1, 2])
    x = batch.features(obs)
    assert x.shape == (*obs.shape[:-1], int(batch.nvec.sum())) and x.dtype == np.float32
    offs = np.concatenate([[0], np.cumsum(batch.nvec)[:-1]])
    for e in range(3):  # loop oracle: component k's value v lights column offs[k] + v
        for i in range(2):
            want = np.zeros(int(batch.nvec.sum()), np.float32)
            want[offs + obs[e, i]] = 1.0
            assert np.array_equal(x[e, i], want)


# ----------------------------------------------------- silent and cryptic inputs (issue 24)
@pytest.mark.parametrize("bad", [1.5, "1", True, np.bool_(True), 1.0, None, np.array([1])])
def test_an_action_that_is_not_an_integer_is_refused(bad):
    """1.5, "1" and True were taken as action 1."""
    env = BoxPushingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"robot_1: action must be an integer 0 \(up\)"):
        env.step({"robot_1": bad, "robot_2": 0})


def test_numpy_integer_actions_are_accepted():
    env = BoxPushingEnv()
    env.reset(seed=0)
    env.step({"robot_1": np.int64(1), "robot_2": np.array(2)})  # what action_space.sample() gives
    assert env.t == 1


def test_an_action_for_an_agent_that_does_not_exist_is_refused():
    env = BoxPushingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no live agent \['robot_3'\]"):
        env.step({"robot_1": 0, "robot_2": 0, "robot_3": 1})
    with pytest.raises(ValueError, match="takes a dict of actions"):
        env.step([0, 0])
    assert env.t == 0  # nothing moved


@pytest.mark.parametrize("goal", [(2.5, 3), (5,), (5, 3, 1), "53", (True, 3), 5])
def test_a_goal_that_is_not_a_cell_of_integers_is_refused(goal):
    """goal=(2.5, 3) became (2, 3)."""
    with pytest.raises(ValueError, match=r"goal must be a cell \(x, y\) of two integers"):
        BoxPushingEnv(goal=goal)


def test_a_goal_of_numpy_integers_is_accepted():
    assert BoxPushingEnv(goal=(np.int64(5), 2)).goal.tolist() == [5, 2]


def test_batch_step_before_reset_is_refused():
    """It returned zero rewards for every board."""
    from rl.envs.box_pushing import BoxPushingBatch

    batch = BoxPushingBatch(3)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        batch.step(np.zeros((3, 2), dtype=np.int64))
    batch.reset([0, 1, 2])
    _, rewards, *_ = batch.step(np.zeros((3, 2), dtype=np.int64))
    assert (rewards != 0).all()  # -1 a step at least: live boards pay


@pytest.mark.parametrize(
    "actions, match",
    [
        (None, r"got shape \(\)"),
        (np.full((3, 2), np.nan), "got dtype float64"),
        (np.full((3, 2), 1.5), "got dtype float64"),
        (np.full((3, 2), True), "got dtype bool"),
        ([[0, 1], [None, 1], [1, 1]], "got dtype object"),
        (np.full((3, 2), 4), r"got values in \[4, 4\]"),
        (np.zeros((2, 2), dtype=np.int64), r"got shape \(2, 2\)"),
    ],
)
def test_batch_actions_are_named_when_wrong(actions, match):
    from rl.envs.box_pushing import BoxPushingBatch

    batch = BoxPushingBatch(3)
    batch.reset([0, 1, 2])
    with pytest.raises(ValueError, match=r"actions must be integers in 0\.\.3 .*" + match):
        batch.step(actions)
