"""Checks of the Chapter 4 exercises (4.1 Bayes filter, 4.2 Dec-Tiger, 4.3 box-pushing sensors).

The oracles: ``rl.pomdp.predict_belief`` / ``condition_belief`` (Definition 4.2), ``rl.maa_star``
and ``rl.evaluate_joint_policy`` (exact Dec-POMDP planning and evaluation), and
``rl.envs.BoxPushingEnv`` (Example 4.1's observations, stepped by the environment).
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

import rl
from book.exercises._checking import Wrong, call, expect_array, fmt
from rl.dec_pomdp import TIGER_ACTIONS, TIGER_OBSERVATIONS, joint_policy_from_function
from rl.envs import BoxPushingEnv
from rl.envs.box_pushing import CELL_VALUES, DIRECTIONS
from rl.pomdp import condition_belief, predict_belief

# ------------------------------------------------------------------------------ 4.1 Bayes filter


def absorbing_transitions(mdp: rl.TabularMDP) -> np.ndarray:
    """T[s', a, s] with terminal states absorbing (rl's filter keeps their mass where it is)."""
    T = np.array(mdp.transitions)
    T[mdp.terminal] = np.eye(mdp.n_states)[mdp.terminal][:, None, :]
    return T


def bayes_filter(module: ModuleType) -> str:
    hunter = rl.pomdp.noisy_treasure_hunt(accuracy=0.7)
    cases = [("the noisy treasure hunter", hunter)] + [
        (f"a random POMDP (seed {k})", rl.pomdp.random_pomdp(5, 3, 4, seed=k)) for k in range(3)
    ]
    for name, pomdp in cases:
        T, Z = absorbing_transitions(pomdp.mdp), pomdp.sensor()
        labels = [str(s) for s in pomdp.mdp.states]
        states, actions, observations = rl.pomdp.sample_episode(
            pomdp, rl.uniform_policy(pomdp.mdp), steps=6, seed=4
        )
        b = np.array(pomdp.mdp.initial)
        for t, (a, o) in enumerate(zip(actions, observations, strict=True)):
            step = f"{name}, step {t + 1} (a = {pomdp.mdp.actions[a]}, o = {pomdp.observations[o]})"
            predicted = predict_belief(pomdp, b, a)
            got = call(module, "predict", T, b.copy(), a)
            expect_array(
                f"predict(...) for {step}", predicted, got, labels,
                hint="the prediction is sum_s' T(s | a, s') b(s'): T[s', a, s] is T(s | a, s'), "
                "so sum over the first axis (b @ T[:, a, :])",
            )  # fmt: skip
            corrected = condition_belief(pomdp, predicted, o)
            got = call(module, "correct", Z, predicted.copy(), o)
            expect_array(
                f"correct(...) for {step}", corrected, got, labels,
                hint="multiply by the likelihood Z(o | s) = Z[s, o] and divide by the sum (eta)",
            )  # fmt: skip
            b = corrected
    states, actions, observations = rl.pomdp.sample_episode(
        hunter, rl.uniform_policy(hunter.mdp), steps=4, seed=5
    )
    beliefs = rl.belief_trajectory(hunter, hunter.mdp.initial, actions, observations)
    where = [str(hunter.mdp.states[s]) for s in states]
    guess = [str(hunter.mdp.states[int(np.argmax(x))]) for x in beliefs]
    return (
        "your filter matches rl.bayes_filter step by step. On one noisy episode the hunter was at "
        f"{', '.join(where)}; his most likely cell under the belief was {', '.join(guess)} "
        f"(P = {', '.join(fmt(float(x.max())) for x in beliefs)})."
    )


# ------------------------------------------------------------------------------ 4.2 Dec-Tiger

TIGER_HORIZON = 3


def dec_tiger(module: ModuleType) -> str:
    tiger = rl.dec_tiger()

    def rule(agent: int, history: tuple[int, ...]) -> int:
        heard = tuple(TIGER_OBSERVATIONS[o] for o in history)
        action = call(module, "tiger_rule", agent, heard)
        if action not in TIGER_ACTIONS:
            raise Wrong(
                f"tiger_rule({agent}, {heard}) should be one of {TIGER_ACTIONS}; got {action!r}"
            )
        return TIGER_ACTIONS.index(action)

    policy = joint_policy_from_function(tiger, rule, TIGER_HORIZON)
    value = rl.evaluate_joint_policy(tiger, policy, TIGER_HORIZON)
    best, _ = rl.maa_star(tiger, TIGER_HORIZON)
    if value < best - 1e-9:
        listen_only = rl.evaluate_joint_policy(
            tiger, joint_policy_from_function(tiger, lambda i, h: 0, TIGER_HORIZON), TIGER_HORIZON
        )
        raise Wrong(
            f"the expected return of your joint policy over {TIGER_HORIZON} steps "
            "(rl.evaluate_joint_policy)", best, value,
            detail=f"the optimum found by rl.maa_star; always listening gives {fmt(listen_only)}",
            hint="a door is worth opening only when the agents are sure enough and have no "
            "steps left to listen; the two agents must open the same door (mixed actions cost "
            "-100 or -101)",
        )  # fmt: skip
    lines = [
        f"  agent {i + 1}: " + " | ".join(rl.dec_pomdp.policy_tree_lines(tiger, policy[i], i))
        for i in range(2)
    ]
    return (
        f"your joint policy earns {fmt(value)} over {TIGER_HORIZON} steps, the optimum "
        f"(rl.maa_star: {fmt(best)}). Each agent decides from what it alone heard:\n"
        + "\n".join(lines)
    )


# ------------------------------------------------------------------------------ 4.3 box pushing

BOX_EPISODES = 40


def box_observations(module: ModuleType) -> str:
    env = BoxPushingEnv(reward="global")
    rng = np.random.default_rng(6)
    states_seen: set[tuple[int, ...]] = set()
    views_seen: set[tuple[int, ...]] = set()
    for episode in range(BOX_EPISODES):
        obs, _ = env.reset(seed=episode)
        for _ in range(env.horizon):
            state = env.state()
            got = np.asarray(call(module, "observe", state.copy(), env.size))
            if got.shape != (2, 4):
                raise Wrong("observe(state, size) has the wrong shape", (2, 4), got.shape)
            for i, agent in enumerate(env.possible_agents):
                for d, direction in enumerate(DIRECTIONS):
                    want, have = int(obs[agent][d]), int(got[i, d])
                    if want != have:
                        raise Wrong(
                            f"observe(state={state.tolist()}) for {agent}, looking {direction}",
                            CELL_VALUES[want],
                            CELL_VALUES[have] if 0 <= have < len(CELL_VALUES) else have,
                            hint="x is the column and y the row, (1, 1) the top-left cell, up is "
                            "(x, y - 1); the big box covers (x_BB, y_BB) and (x_BB, y_BB + 1); a "
                            "delivered box reads (0, 0); wall > B > BB > robot > nothing",
                        )  # fmt: skip
            states_seen.add(tuple(state.tolist()))
            views_seen.add(tuple(int(v) for v in obs["robot_1"]))
            actions = {a: int(rng.integers(4)) for a in env.agents}
            obs, _, terminations, truncations, _ = env.step(actions)
            if any(terminations.values()) or any(truncations.values()):
                break
    return (
        f"your sensor model agrees with BoxPushingEnv on {len(states_seen)} states of "
        f"{BOX_EPISODES} random episodes. It is deterministic, yet those states gave robot_1 only "
        f"{len(views_seen)} different observations: many states look alike from where it stands "
        "(Example 4.1's partial observability, and why Example 4.3 shares observations)."
    )
