"""Chapter 4 of the report, run: POMDPs and the Bayes filter, Dec-POMDPs, and box pushing.

``python -m book.chapter4`` prints each check of Chapter 4 beside the report's value (✓ where they
agree, ERRATUM where the report is wrong and why):

* Section 4.1: the drunk treasure hunter of Example 3.1 with a noisy sensor (he reads his cell
  correctly with probability p = 0.8), his belief over the 2 x 2 grid along a sampled episode by
  the Bayes filter of Definition 4.2, checked against the posterior obtained by enumerating every
  state trajectory.
* Section 4.2: Dec-Tiger (Definition 4.3; the MADP toolbox's rewards), solved exactly: brute force
  over policy-tree pairs and MAA* (``rl.dec_pomdp``), against the published optimal values, with
  the time each horizon took; and the joint policy that two independent REINFORCE learners find.
* Examples 4.1-4.3: the box-pushing environment (``rl.envs.BoxPushingEnv``): its rewards against
  the printed ones, the report's contradictions, and a short credit-assignment experiment
  (independent learners under the global reward, local rewards, and local rewards with
  communication; the table comes from the runs, ``--iterations`` sets their length).

It writes ``runs/chapter4.rrd``: the hunter's belief step by step (timeline ``step``), one
box-pushing episode, and the experiment's learning curves. Open it with ``rerun runs/chapter4.rrd``.
"""

# %%
from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

from book.common import Checks, cli_args, runs_dir
from flocking.render import (
    PALETTE,
    Plot,
    figure_blueprint,
    log_description,
    plots_bounds,
    series_colour,
    start_recording,
)
from rl.dec_pomdp import (
    brute_force_optimum,
    centralised_pomdp_value,
    dec_tiger,
    evaluate_joint_policy,
    maa_star,
    policy_tree_lines,
)
from rl.envs.box_pushing import _MOVES, CELL_VALUES, DIRECTIONS, BoxPushingBatch, BoxPushingEnv
from rl.pomdp import belief_trajectory, condition_belief, noisy_treasure_hunt, sample_episode
from rl.reinforce_algorithms import History, discounted_returns

R1, R2 = "robot_1", "robot_2"


# %% [markdown]
# ## Section 4.1: the noisy treasure hunter's belief (Definition 4.2)


# %%
# ---------------------------------------------------------------------------------- Section 4.1
def brute_force_posterior(pomdp, actions, observations) -> np.ndarray:
    """P(S_T | history) by summing over every state trajectory (the oracle for the filter)."""
    mdp = pomdp.mdp
    T, Z, S = mdp.transitions, pomdp.sensor(), pomdp.n_states
    post = np.zeros(S)
    for traj in itertools.product(range(S), repeat=len(actions) + 1):
        p = mdp.initial[traj[0]]
        for t, (a, o) in enumerate(zip(actions, observations, strict=True)):
            s, s2 = traj[t], traj[t + 1]
            p *= (float(s == s2) if mdp.terminal[s] else T[s, a, s2]) * Z[s2, o]
        post[traj[-1]] += p
    return post / post.sum()


def belief_section(book: Checks, accuracy: float = 0.8, seed: int = 4):
    book.section(f"Section 4.1: the drunk treasure hunter with a noisy sensor (p = {accuracy})")
    pomdp = noisy_treasure_hunt(accuracy)
    mdp = pomdp.mdp
    # he walks down, then right (the optimal plan from (1,1)), and keeps trying "right"
    plan = [mdp.action_index(a) for a in ("down", "right", "right", "down", "right", "right")]
    states, actions, obs = sample_episode(pomdp, lambda t: plan[t], steps=len(plan), seed=seed)
    beliefs = belief_trajectory(pomdp, mdp.initial, actions, obs)
    for t in range(len(beliefs)):
        where = f"true {mdp.states[states[t]]}" + (
            f", reads {pomdp.observations[obs[t - 1]]} after '{mdp.actions[actions[t - 1]]}'"
            if t
            else ""
        )
        book.show(f"b_{t}  ({where})", np.round(beliefs[t], 4).tolist())
    book.compare("b_0 = lambda (Definition 4.2)", beliefs[0].tolist(), mdp.initial.tolist())
    oracle = [brute_force_posterior(pomdp, actions[:t], obs[:t]) for t in range(1, len(beliefs))]
    book.compare(
        "Bayes filter = posterior over every state trajectory",
        bool(np.allclose(beliefs[1:], oracle, atol=1e-12)),
        True,
    )
    book.compare(
        "every b_t is a distribution",
        bool(np.allclose(beliefs.sum(1), 1) and beliefs.min() >= 0),
        True,
    )
    # Definition 4.2 conditions on o_0 but sets b_0 = lambda: with a uniform start and o_0 read
    # at (1,1), the posterior of (1,1) is 0.8, not lambda's 0.25.
    b0 = condition_belief(pomdp, np.full(4, 0.25), (1, 1))
    book.compare(
        "b_0((1,1)) given o_0 = (1,1), uniform lambda",
        round(float(b0[0]), 4),
        0.25,
        note="Definition 4.2's history h_t = (o_0, a_0, ..., o_t, a_{t-1}) contains o_0, yet it sets "
        "b_0 = lambda; conditioning on o_0 gives eta Z(o_0|s) lambda(s) (rl.pomdp's "
        "belief_trajectory(initial_observation=...)). Its prose conditions on O_1..O_t and "
        "A_1..A_{t-1}, leaving out a_0, which the filter's first step needs",
    )
    return states, actions, obs, beliefs, pomdp


# %% [markdown]
# ## Dec-Tiger: solved exactly, and independent learners


# %%
# ---------------------------------------------------------------------------------- Section 4.2
def tiger_section(book: Checks, max_horizon: int = 4, learner_updates: int = 400) -> dict:
    book.section("Section 4.2: Dec-Tiger solved exactly (MADP dectiger.dpomdp, accuracy 0.85)")
    tiger = dec_tiger()
    book.show(
        "note",
        "Dec-Tiger's observations depend on the joint action (opening a door resets the tiger and "
        "makes hearing uninformative): Definition 4.3's Z(o | s) is the special case; rl.dec_pomdp "
        "takes Z(o | s', a) as Oliehoek and Amato (2016) do",
    )
    published = {1: -2.0, 2: -4.0, 3: 5.19, 4: 4.80, 5: 7.03}
    if not 4 <= max_horizon <= 5:
        raise ValueError(
            f"--tiger-horizon must be 4 or 5 (published values up to 5), got {max_horizon}"
        )
    out = {}
    for h in range(1, max_horizon + 1):
        t0 = time.perf_counter()
        v, pol = maa_star(tiger, h)
        dt = time.perf_counter() - t0
        book.compare(f"Dec-Tiger optimal value, h = {h} (published)", round(v, 2), published[h])
        book.show(f"  MAA* h = {h}: value, seconds", f"{v:.4f}   {dt:.3f} s")
        bound = centralised_pomdp_value(tiger, tiger.mdp.initial, h)[0]
        book.show(f"  Q_POMDP upper bound (shared observations), h = {h}", round(float(bound), 4))
        out[h] = (v, pol, dt)
    for h in (2, 3):
        t0 = time.perf_counter()
        v_bf, _ = brute_force_optimum(tiger, h)
        dt = time.perf_counter() - t0
        book.compare(
            f"brute force over tree pairs = MAA*, h = {h}", round(v_bf, 9), round(out[h][0], 9)
        )
        book.show(f"  brute force h = {h}: seconds", f"{dt:.3f} s")
    try:
        maa_star(tiger, 5, cluster=False)
    except ValueError as err:
        book.show("h = 5 without clustering histories", str(err))
    if max_horizon < 5:
        book.show(
            "h = 5", "reachable with lossless clustering: --tiger-horizon 5 (about 15 s more)"
        )
    h = max_horizon
    for i in range(2):
        for line in policy_tree_lines(tiger, out[h][1][i], i):
            book.show(f"  optimal h = {h}, agent {i + 1}", line)
    curves, learned_values = {}, {}
    for h in (3, 4):
        for seed in range(3):
            learned, curve = independent_learners(tiger, h, updates=learner_updates, seed=seed)
            v_learn = evaluate_joint_policy(tiger, learned, h)
            curves[(h, seed)], learned_values[(h, seed)] = curve, v_learn
            book.show(
                f"independent REINFORCE learners, h = {h}, seed {seed}: exact value of their "
                "greedy joint policy",
                f"{v_learn:.4f}   (optimum {out[h][0]:.4f})",
            )
            if h == 4 and v_learn < out[h][0] - 1e-9:
                for i in range(2):
                    for line in policy_tree_lines(tiger, learned[i], i):
                        book.show(f"  learned, seed {seed}, agent {i + 1}", line)
    return {"values": out, "learner_curves": curves, "learner_values": learned_values}


def independent_learners(tiger, horizon: int, updates: int, seed: int, batch: int = 256):
    """Two independent REINFORCE learners on Dec-Tiger: each a softmax table over its own
    observation histories, updated from the shared return of sampled episodes (no critic, a mean
    baseline). Returns their greedy tables and the mean return per update."""
    rng = np.random.default_rng(seed)
    A, O = 3, 2
    n_hist = [O**t for t in range(horizon)]
    offsets = np.concatenate([[0], np.cumsum(n_hist)])
    theta = [np.zeros((offsets[-1], A)) for _ in range(2)]
    T, Z, r = tiger.mdp.transitions, tiger.observation_model, tiger.rewards
    curve = []
    for _ in range(updates):
        s = rng.choice(2, size=batch, p=tiger.mdp.initial)
        hist = np.zeros((2, batch), dtype=np.int64)
        G = np.zeros(batch)
        taken = [[], []]
        for t in range(horizon):
            acts = []
            for i in range(2):
                row = offsets[t] + hist[i]
                logits = theta[i][row]
                p = np.exp(logits - logits.max(1, keepdims=True))
                p /= p.sum(1, keepdims=True)
                a = (rng.random(batch)[:, None] > np.cumsum(p, 1)).sum(1)
                acts.append(a)
                taken[i].append((row, a, p))
            ja = acts[0] * A + acts[1]
            G += r[s, ja]
            s2 = (rng.random(batch)[:, None] > np.cumsum(T[s, ja], 1)).sum(1)
            jo = (rng.random(batch)[:, None] > np.cumsum(Z[ja, s2], 1)).sum(1)
            hist = hist * O + np.stack([jo // O, jo % O])
            s = s2
        adv = G - G.mean()
        for i in range(2):
            grad = np.zeros_like(theta[i])
            for row, a, p in taken[i]:
                g = -p * adv[:, None]
                g[np.arange(batch), a] += adv
                np.add.at(grad, row, g)
            theta[i] += 0.5 * grad / batch / 10.0
        curve.append(float(G.mean()))
    greedy = tuple(
        [theta[i][offsets[t] : offsets[t + 1]].argmax(1).astype(np.int64) for t in range(horizon)]
        for i in range(2)
    )
    return greedy, np.array(curve)


# %% [markdown]
# ## Examples 4.1-4.3: box pushing


# %%
# ---------------------------------------------------------------------------- Examples 4.1-4.3
def _place(env, r1, r2, small, big):
    env.reset(seed=0)
    env.robots = np.array([r1, r2], dtype=np.int64)
    env.small = None if small is None else np.array(small, dtype=np.int64)
    env.big = None if big is None else np.array(big, dtype=np.int64)
    return env


def box_pushing_section(book: Checks) -> None:
    book.section("Examples 4.1-4.3: box pushing (rl.envs.BoxPushingEnv)")
    UP, DOWN, LEFT, RIGHT = range(4)
    env = _place(BoxPushingEnv(), (3, 3), (1, 5), (4, 3), (2, 1))
    _, rew, *_ = env.step({R1: RIGHT, R2: UP})
    book.compare("Example 4.1: small box on goal (global)", rew[R1], 40.0)
    book.compare(
        "Example 4.1: R1 wanders while R2 delivers the small box: R1's reward",
        _place(BoxPushingEnv(), (1, 5), (3, 3), (4, 3), (2, 1)).step({R1: UP, R2: RIGHT})[1][R1],
        40.0,
    )
    local = _place(BoxPushingEnv(reward="local"), (1, 5), (3, 3), (4, 3), (2, 1))
    _, rew_local, *_ = local.step({R1: UP, R2: RIGHT})
    book.show(
        "  the same step under Example 4.2's local rewards: R1, R2", [rew_local[R1], rew_local[R2]]
    )
    env = _place(BoxPushingEnv(), (3, 3), (3, 4), None, (4, 3))
    _, rew, term, *_ = env.step({R1: RIGHT, R2: RIGHT})
    book.compare("Example 4.1: big box on goal (both push from the same side)", rew[R1], 100.0)
    env = _place(BoxPushingEnv(), (2, 2), (4, 2), (5, 5), (2, 4))
    _, rew, *_ = env.step({R1: RIGHT, R2: LEFT})
    book.compare("Example 4.1: robots collide", rew[R1], -5.0)
    _, rew, *_ = env.step({R1: UP, R2: DOWN})
    book.compare("Example 4.1: otherwise", rew[R1], -1.0)
    env = _place(BoxPushingEnv(reward="local"), (2, 3), (1, 5), (3, 3), (2, 1))
    _, rew, *_ = env.step({R1: RIGHT, R2: UP})
    book.compare("Example 4.2: R_i when robot i moves the small box towards the goal", rew[R1], 0.8)
    book.compare("Example 4.2: the other robot meanwhile", rew[R2], -1.0)
    env = _place(BoxPushingEnv(reward="local"), (3, 3), (3, 4), None, (4, 3))
    _, rew_l, *_ = env.step({R1: RIGHT, R2: RIGHT})
    book.compare("Example 4.2: big box on goal, R_i", rew_l[R1], 100.0)
    book.compare(
        "Example 4.2: R_1 + R_2 = R (big box on goal)",
        rew_l[R1] + rew_l[R2],
        100.0,
        note="Example 4.2 says the local rewards are summed to give the global reward; the "
        "printed R_i sum to 200 on the big box, -2 for an ordinary step (R: -1) and 0.8 - 1 = -0.2 "
        "when the small box reaches the goal (R: 40). The sum is a different reward, not Example "
        "4.1's",
    )
    env = BoxPushingEnv()
    book.compare(
        "p(i, up) - x_i with (1,1) the top-left cell",
        tuple(int(v) for v in _MOVES[DIRECTIONS.index("up")]),
        (0, 1),
        note="Example 4.1 puts (1,1) at the top left and (5,5) at the bottom right, so y grows "
        "downwards, yet p(i, up) = (x_i, y_i + 1): that is the cell below. We keep the top-left "
        "origin and move up to (x_i, y_i - 1) (and read p(i, left) = (x_i - 1, y) as y_i)",
    )
    env = _place(BoxPushingEnv(), (3, 4), (1, 1), (5, 5), (2, 3))
    book.compare(
        "o_{i,left} beside the big box's bottom half",
        CELL_VALUES[int(env._observe()[R1][2])],
        "nothing",
        note="Example 4.1's cases test p(i,d) = x_BB, the top half only, so the bottom half of BB "
        "would read 'nothing'; we read BB on both halves",
    )
    env = _place(BoxPushingEnv(), (3, 3), (3, 2), (5, 5), (2, 4))
    book.compare(
        "o_{i,up} with the other robot in that cell",
        CELL_VALUES[int(env._observe()[R1][0])],
        "nothing",
        note="Example 4.1's O_i has no 'robot' value, but Example 4.2 says a robot knows where the "
        "other is when it is adjacent and Example 4.3 lists 'robot' among the values; we observe it",
    )
    # what the only layout consistent with "the top half" implies for reachability
    rows = []
    for seed in range(2000):
        env.reset(seed=seed)
        rows.append(env.big[1] == env.goal[1])
    book.show(
        "initial states whose big box starts in G's row (the only ones it can reach G from)",
        f"{np.mean(rows):.3f}",
    )


# %% [markdown]
# ## The credit-assignment experiment


# %%
# --------------------------------------------------------------- the credit-assignment experiment
def train_independent(
    setting: str,
    iterations: int,
    seed: int,
    boards: int = 128,
    lr: float = 0.3,
    gamma: float = 0.95,
    eval_boards: int = 400,
) -> dict:
    """Two independent REINFORCE learners on box pushing, each on its own observation and its
    own reward signal: a linear softmax on one-hot observation features per robot. Each iteration
    plays ``boards`` episodes at once (:class:`rl.envs.box_pushing.BoxPushingBatch`) and takes one
    step along sum_t grad log pi(a_t|o_t) A_t, A_t the discounted reward-to-go normalised over
    the batch (the baseline).

    ``setting`` is "global" (Example 4.1's reward), "local" (Example 4.2's) or "local+comm"
    (Example 4.3's observations). The evaluation plays ``eval_boards`` unseen starts, sampling
    actions, and always scores Example 4.1's global reward.
    """
    comm = setting == "local+comm"
    reward = "global" if setting == "global" else "local"
    env = BoxPushingBatch(boards, reward=reward, communication=comm)
    nvec = env.nvec
    rng = np.random.default_rng(seed)
    W = np.zeros((2, int(nvec.sum()), 4))

    def act(obs: np.ndarray):
        X = env.features(obs)  # [E, 2, F]
        z = np.einsum("erf,rfa->era", X, W)
        p = np.exp(z - z.max(-1, keepdims=True))
        p /= p.sum(-1, keepdims=True)
        a = np.minimum((rng.random(p.shape[:2])[..., None] > np.cumsum(p, -1)).sum(-1), 3)
        return X, a, p

    curve = []
    for it in range(iterations):
        obs = env.reset(seed * 10**6 + it * boards + np.arange(boards))
        Xs, As, Ps, Rs, Ls = [], [], [], [], []
        while env.live.any():
            X, a, p = act(obs)
            live = env.live.copy()
            obs, r, *_ = env.step(a)
            Xs.append(X), As.append(a), Ps.append(p), Rs.append(r), Ls.append(live)
        R, L = np.array(Rs), np.array(Ls)  # [T, E, 2], [T, E]
        G = discounted_returns(R.reshape(len(R), -1), gamma).reshape(R.shape)  # (3.2)
        X, A, P = np.array(Xs), np.array(As), np.array(Ps)
        for i in range(2):
            adv = G[..., i][L]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            Pi, Ai = P[..., i, :][L], A[..., i][L]
            grad = -Pi * adv[:, None]
            grad[np.arange(len(Ai)), Ai] += adv
            W[i] += lr * X[..., i, :][L].T @ grad / len(Ai)
        curve.append(float(R[..., 0].sum(0).mean()))
    ev = BoxPushingBatch(eval_boards, reward="global", communication=comm)
    obs = ev.reset(10**8 + np.arange(eval_boards))
    big = small = pushes = coll = ret = 0.0
    while ev.live.any():
        _, a, _ = act(obs)
        obs, r, _, _, info = ev.step(a)
        big += info["big_delivered"].sum()
        small += info["small_delivered"].sum()
        pushes += info["pushed_small"].sum()
        coll += info["collision"].sum()
        ret += r[:, 0].sum()
    n = eval_boards
    return {
        "big_rate": big / n,
        "small_per_ep": small / n,
        "pushes_per_ep": pushes / n,
        "collisions_per_ep": coll / n,
        "global_return": ret / n,
        "curve": np.array(curve),
    }


def experiment_section(book: Checks, iterations: int, seeds: int) -> dict:
    book.section(
        f"Examples 4.1-4.3: independent learners, {iterations} x 128 training episodes x "
        f"{seeds} seeds"
    )
    results, means = {}, {}
    header = (
        f"  {'setting':<12} {'big box rate':>12} {'small/ep':>9} {'pushes/ep':>10} "
        f"{'collisions/ep':>14} {'return':>8}"
    )
    rows = [header]
    for setting in ("random", "global", "local", "local+comm"):
        runs = [
            train_independent("global" if setting == "random" else setting,
                              0 if setting == "random" else iterations, seed)
            for seed in range(seeds)
        ]  # fmt: skip
        results[setting] = runs
        m = {k: float(np.mean([r[k] for r in runs])) for k in runs[0] if k != "curve"}
        means[setting] = m
        rows.append(
            f"  {setting:<12} {m['big_rate']:>12.3f} {m['small_per_ep']:>9.3f} "
            f"{m['pushes_per_ep']:>10.3f} "
            f"{m['collisions_per_ep']:>14.3f} {m['global_return']:>8.2f}"
        )
    print("\n".join(rows))
    print(
        "  (evaluation: 400 unseen starts per seed, actions sampled, scored with Example 4.1's "
        "global reward; pushes/ep counts Example 4.2's 'moved the small box towards the goal', "
        "both robots; 'random' is the untrained uniform policy)"
    )
    rand = means["random"]
    for setting in ("global", "local", "local+comm"):
        m = means[setting]
        book.show(
            f"{setting}: collisions, pushes, return vs random",
            f"x{m['collisions_per_ep'] / max(rand['collisions_per_ep'], 1e-9):.2f}, "
            f"x{m['pushes_per_ep'] / max(rand['pushes_per_ep'], 1e-9):.2f}, "
            f"{m['global_return'] - rand['global_return']:+.2f}",
        )
    book.show(
        "note",
        "a robot observes only its four neighbouring cells: nothing tells it where G is, so no "
        "policy on these observations can steer a box to G except by chance and the walls, and "
        "the big box (which moves only sideways, from G's row) needs both robots in place at "
        "once. What can be learnt from these observations is to avoid the other robot; the rows "
        "above say how far each reward and Example 4.3's communication get with that",
    )
    return results


# %% [markdown]
# ## The recording (`runs/chapter4.rrd`)


# %%
# ------------------------------------------------------------------------------------ recording
SMOOTHING = 5  # iterations in the running mean of the box-pushing curves


def _smoothed_mean(curves: list[np.ndarray]) -> np.ndarray:
    """The mean over seeds (cut to the shortest run), then the trailing running mean of
    ``SMOOTHING`` iterations that rl's ``History.running_mean`` takes of episode returns."""
    n = min(len(c) for c in curves)
    mean = np.mean([c[:n] for c in curves], axis=0)
    return History("mean over seeds", episode_returns=list(mean)).running_mean(SMOOTHING)


def write_recording(path: Path, belief, tiger, experiment) -> Path:
    import rerun as rr
    import rerun.blueprint as rrb

    tiger_plots, training_plots = {}, {}
    for h in sorted({h for h, _ in tiger["learner_curves"]}):
        curves = [c for (hh, _), c in tiger["learner_curves"].items() if hh == h]
        optimum = float(tiger["values"][h][0]) if h in tiger["values"] else None
        lo = min(float(np.min(c)) for c in curves)
        hi = max([float(np.max(c)) for c in curves] + ([optimum] if optimum is not None else []))
        tiger_plots[h] = Plot(
            f"dec_tiger/h{h}",
            x_range=(0, max(len(c) for c in curves) - 1),
            y_range=(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)),
            x_label="update (256 episodes each)",
            y_label=f"Dec-Tiger h = {h}: mean return of the batch",
            legend_width=1.7,
            offset=(0.0, 3.7 * len(tiger_plots)),
        )
    settings = [(k, runs) for k, runs in experiment.items() if any(len(r["curve"]) for r in runs)]
    if settings:
        values = np.concatenate(
            [_smoothed_mean([r["curve"] for r in runs if len(r["curve"])]) for _, runs in settings]
        )
        lo, hi = float(values.min()), float(values.max())
        longest = max(len(r["curve"]) for _, runs in settings for r in runs)
        training_plots["box_pushing"] = Plot(
            "training",
            x_range=(0, max(longest - 1, 1)),
            y_range=(lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9)),
            x_label="training iteration (128 episodes each)",
            y_label=f"robot 1's mean return (mean of seeds, {SMOOTHING}-iteration running mean)",
            legend_width=1.7,
        )
    blueprint = figure_blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/belief",
                    name="the noisy treasure hunter's belief b_t (Def. 4.2)",
                    visual_bounds=rrb.VisualBounds2D(x_range=[0.4, 2.6], y_range=[0.2, 2.6]),
                ),
                rrb.Spatial2DView(
                    origin="/box_pushing",
                    name="Figure 4.3's board: a box-pushing episode (random actions)",
                    visual_bounds=rrb.VisualBounds2D(x_range=[0.3, 5.7], y_range=[0.3, 5.7]),
                ),
            ),
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/dec_tiger",
                    name="Dec-Tiger: independent learners",
                    visual_bounds=plots_bounds(list(tiger_plots.values())),
                ),
                *(
                    rrb.Spatial2DView(
                        origin="/training",
                        name="box pushing: credit assignment",
                        visual_bounds=plot.bounds(),
                    )
                    for plot in training_plots.values()
                ),
            ),
        ),
        timeline="step",
        main_share=4.0,
    )
    rec = start_recording("gibbs_marl_chapter4", path, blueprint)
    states, actions, obs, beliefs, pomdp = belief
    centers = np.array([[c, r] for r, c in pomdp.mdp.states], dtype=float)
    rec.log(
        "belief/cells",
        rr.Boxes2D(
            centers=centers,
            half_sizes=[[0.48, 0.48]] * 4,
            colors=(200, 200, 200),
            radii=rr.Radius.ui_points(1.0),
        ),
        static=True,
    )
    rec.log("belief/fill", rr.Transform3D(translation=[0.5, 0.5, 0.0]), static=True)
    for t, b in enumerate(beliefs):
        rec.set_time("step", sequence=t)
        fill = np.zeros((2, 2, 3), np.uint8)  # blue, brighter = more probable
        for (r, c), p in zip(pomdp.mdp.states, b, strict=True):
            fill[r - 1, c - 1] = (np.array([40, 90, 230]) * (0.15 + 0.85 * p)).astype(np.uint8)
        rec.log("belief/fill", rr.Image(fill))
        rec.log(
            "belief/labels",
            rr.Points2D(
                centers - [0.0, 0.3],
                radii=0.0,
                colors=(240, 240, 240),
                labels=[f"{s}: b = {p:.3f}" for s, p in zip(pomdp.mdp.states, b, strict=True)],
                show_labels=True,
            ),
        )
        rec.log(
            "belief/true_state",
            rr.Points2D([centers[states[t]] + [0.0, 0.15]], radii=0.08, colors=[[230, 40, 40]]),
        )
    env = BoxPushingEnv(seed=3)
    env.reset()
    rng = np.random.default_rng(0)
    edges = np.arange(env.size + 1) + 0.5
    lines = [[[x, edges[0]], [x, edges[-1]]] for x in edges]
    lines += [[[edges[0], y], [edges[-1], y]] for y in edges]
    rec.log(
        "box_pushing/grid",
        rr.LineStrips2D(lines, colors=(90, 90, 90), radii=rr.Radius.ui_points(1.0)),
        static=True,
    )
    t = 0
    while True:
        rec.set_time("step", sequence=t)
        cells = [tuple(env.goal)] + ([] if env.small is None else [tuple(env.small)])
        cells += env._big_cells()
        kinds = ["G"] + ([] if env.small is None else ["b"]) + ["B"] * len(env._big_cells())
        palette = {"G": [60, 180, 60], "b": [200, 150, 60], "B": [140, 90, 40]}
        rec.log(
            "box_pushing/cells",
            rr.Boxes2D(
                centers=np.array(cells, dtype=float),
                half_sizes=[[0.42, 0.42]] * len(cells),
                colors=[palette[k] for k in kinds],
                radii=rr.Radius.ui_points(2.5),
            ),
        )
        robots = env.robots.astype(float)
        rec.log(
            "box_pushing/robots",
            rr.Points2D(robots, radii=0.28, colors=[[40, 90, 220], [220, 60, 160]]),
        )
        rec.log(
            "box_pushing/labels",
            rr.Points2D(
                np.concatenate([np.array(cells, dtype=float), robots]) - [0.0, 0.12],
                radii=0.0,
                colors=(245, 245, 245),
                labels=kinds + ["R1", "R2"],
                show_labels=True,
            ),
        )
        if not env.agents:
            break
        env.step({R1: int(rng.integers(4)), R2: int(rng.integers(4))})
        t += 1
    for h, plot in tiger_plots.items():
        plot.log_axes(rec)
        for (hh, seed), curve in tiger["learner_curves"].items():
            if hh == h:
                plot.log_line(
                    rec, f"seed_{seed}", np.arange(len(curve)), curve, series_colour(seed),
                    f"learners, seed {seed}",
                )  # fmt: skip
        if h in tiger["values"]:
            optimum = float(tiger["values"][h][0])
            plot.log_line(
                rec, "optimum", [0, len(curve) - 1], [optimum] * 2, PALETTE[-1],
                f"optimum {optimum:.4f} (MAA*)", width=0.75,
            )  # fmt: skip
        plot.log_legend(rec)
    for plot in training_plots.values():
        plot.log_axes(rec)
        for i, (setting, runs) in enumerate(settings):
            curve = _smoothed_mean([r["curve"] for r in runs if len(r["curve"])])
            plot.log_line(
                rec, setting.replace("+", "_"), np.arange(len(curve)), curve,
                series_colour(3 + i), f"{setting} ({len(runs)} seed{'s' * (len(runs) > 1)})",
            )  # fmt: skip
        plot.log_legend(rec)
    log_description(rec, DESCRIPTION)
    rec.flush()
    rec.disconnect()
    return path


DESCRIPTION = """# Chapter 4: partial observability and many agents

Top left: the noisy treasure hunter's **belief** b_t (Definition 4.2) along a sampled episode,
brighter blue = more probable, the red dot the true state; scrub `step` in the time panel.
Top right: the box-pushing board of **Figure 4.3** (Example 4.1) through one episode of random
actions: G the goal, b the small box, B the big box (two cells), R1 and R2 the robots.

Bottom left: Dec-Tiger, two independent REINFORCE learners per horizon (one colour per seed,
the same in both plots), the batch's mean return per update beside the exact optimum (grey).
Bottom right: box pushing's credit-assignment experiment, robot 1's mean return per iteration
for each trained reward setting (global, local, local + communication; the mean over seeds,
smoothed over 5 iterations).
"""


# %% [markdown]
# ## Run the chapter


# %%
def main(argv: list[str] | None = None) -> Checks:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="recording path")
    parser.add_argument(
        "--iterations", type=int, default=60, help="training iterations (128 episodes each) per run"
    )
    parser.add_argument("--seeds", type=int, default=2, help="training seeds per setting")
    parser.add_argument("--tiger-horizon", type=int, default=4)
    args = parser.parse_args(cli_args(argv))
    book = Checks("Chapter 4")
    belief = belief_section(book)
    tiger = tiger_section(book, args.tiger_horizon)
    box_pushing_section(book)
    experiment = experiment_section(book, args.iterations, args.seeds)
    rrd = args.out if args.out is not None else runs_dir() / "chapter4.rrd"
    write_recording(rrd, belief, tiger, experiment)
    print(f"\nwrote {rrd}")
    book.summary()
    return book


# %%
if __name__ == "__main__":
    main()
