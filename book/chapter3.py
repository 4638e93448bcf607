"""Chapter 3 of the report, run: the treasure hunt, Bellman's equation and the policy gradient.

``python -m book.chapter3`` prints every worked example of Sections 3.1-3.2.4 beside the report's
value (✓ where they agree, ERRATUM where the report is wrong and why) — with Definition 3.5's and
REINFORCE's last reward, the Gaussian policy of Section 3.2.1, Definition 3.10's eta for gamma < 1
by Monte Carlo, the baseline's update and Algorithm 3's returns computed — the optimal policy of the
treasure hunt from policy and value iteration, and writes ``runs/chapter3.rrd``: the grid's values
under the uniform policy (Figure 3.3; infinite horizon and the 10-step task) and under the optimal
policy, with its arrows, and value iteration's sweeps as a plot. Open it with
``rerun runs/chapter3.rrd``. Its last section (Section 3.2.3) trains REINFORCE (Algorithm 1) and
REINFORCE with baseline (Algorithm 2) on the treasure hunt and on CartPole-v1 for a few seconds and
adds both learning curves to the recording (``/training/...``, static plots with titled axes).
"""

# %%
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

import rl
from book.common import Checks, runs_dir
from flocking.render import Plot, figure_blueprint, log_description, series_colour, start_recording
from rl.envs import TreasureHuntEnv
from rl.treasure_hunt import DIAMOND, l1_distance

ARROW = {"up": (0.0, -0.25), "down": (0.0, 0.25), "left": (-0.25, 0.0), "right": (0.25, 0.0)}


# %% [markdown]
# ## Helpers: Monte Carlo returns, the autograd gradient, value iteration's sweeps


# %%
def monte_carlo(env: TreasureHuntEnv, policy: np.ndarray, n: int, seed: int) -> tuple[float, float]:
    """Mean return of n episodes of the Gymnasium environment and its standard error."""
    rng = np.random.default_rng(seed)
    returns = np.empty(n)
    for i in range(n):
        s, _ = env.reset(seed=seed + i)
        g, done = 0.0, False
        while not done:
            s, r, term, trunc, _ = env.step(int(rng.choice(4, p=policy[s])))
            g += r
            done = term or trunc
        returns[i] = g
    return float(returns.mean()), float(returns.std(ddof=1) / np.sqrt(n))


def autograd_gradient(mdp: rl.TabularMDP, logits: np.ndarray) -> np.ndarray:
    """grad of J(theta) = lambda^T v_pi, v_pi from the linear solve of (3.1), by torch autograd."""
    theta = torch.tensor(logits, requires_grad=True)
    pi = torch.softmax(theta, dim=1)
    keep = np.flatnonzero(~mdp.terminal)
    T = torch.tensor(mdp.transitions)[keep][:, :, keep]
    R = torch.tensor(mdp.rewards)[keep]
    T_all = torch.tensor(mdp.transitions)[keep]
    P = torch.einsum("sa,sat->st", pi[keep], T)
    r = torch.einsum("sa,sat,sat->s", pi[keep], T_all, R)
    v = torch.linalg.solve(torch.eye(len(keep), dtype=torch.float64) - mdp.gamma * P, r)
    (torch.tensor(mdp.initial[keep]) @ v).backward()
    return theta.grad.numpy()


def value_iteration_history(mdp: rl.TabularMDP, sweeps: int) -> np.ndarray:
    """v_k for k = 0..sweeps of value iteration, [sweeps + 1, S] (for the recording)."""
    out = np.zeros((sweeps + 1, mdp.n_states))
    for k in range(sweeps):
        q = np.nan_to_num(rl.action_values(mdp, out[k]), nan=-np.inf)
        out[k + 1] = np.where(mdp.terminal, 0.0, q.max(axis=1))
    return out


# %% [markdown]
# ## Figure 3.3: the treasure hunt's value grids


# %%
def _colors(values: np.ndarray) -> np.ndarray:
    """Red for negative values, green for positive, scaled by the largest magnitude."""
    scale = max(float(np.abs(values).max()), 1e-9)
    x = np.clip(values / scale, -1.0, 1.0)
    red = np.where(x < 0, 200, 200 * (1 - x))
    green = np.where(x > 0, 180, 180 * (1 + x))
    return np.stack([red, green, np.full_like(x, 60), np.full_like(x, 255)], axis=1).astype(
        np.uint8
    )


PANEL_STEP = 2.6  # Figure 3.3's grids side by side: each 2 x 2 grid spans x in [0.5, 2.5]
NAMES = {(1, 1): "start", (1, 2): "pit", (2, 1): "", (2, 2): "diamond"}


def log_grid(
    rec, path: str, mdp: rl.TabularMDP, v: np.ndarray, policy: np.ndarray | None, title: str = ""
) -> None:
    """One panel of Figure 3.3: the 2 x 2 grid, each cell filled by its value and labelled with
    it inside the cell, the panel titled above the grid and, with a policy, its greedy arrows."""
    import rerun as rr

    centers = np.array([[c, r] for r, c in mdp.states], dtype=float)
    colours = _colors(v)
    fill = np.zeros((2, 2, 3), np.uint8)  # the cells filled, dimmed so the labels read on them
    for (r, c), colour in zip(mdp.states, colours, strict=True):
        fill[r - 1, c - 1] = (0.45 * colour[:3]).astype(np.uint8)
    rec.log(
        f"{path}/fill",
        rr.Transform3D(translation=[0.5, 0.5, 0.0]),
        rr.Image(fill),
        static=True,
    )
    rec.log(
        f"{path}/cells",
        rr.Boxes2D(
            centers=centers,
            half_sizes=[[0.48, 0.48]] * len(v),
            colors=colours,
            radii=rr.Radius.ui_points(2.0),
        ),
        static=True,
    )
    # a label is drawn centred under its point: the cell's name, then its value, in the cell
    names = [f"{s} {NAMES[s]}".strip() for s in mdp.states]
    values = [f"v = {x:.4g}" for x in v]
    rec.log(
        f"{path}/labels",
        rr.Points2D(
            np.concatenate([centers - [0.0, 0.32], centers - [0.0, 0.1]]),
            radii=0.0,
            colors=(240, 240, 240),
            labels=names + values,
            show_labels=True,
        ),
        static=True,
    )
    rec.log(
        f"{path}/title",
        rr.Points2D(
            [[1.5, 0.12]], radii=0.0, colors=(240, 240, 240), labels=[title], show_labels=True
        ),
        static=True,
    )
    rec.log(f"{path}/values", rr.Tensor(v.reshape(2, 2), dim_names=["row", "column"]), static=True)
    if policy is not None:
        acts = [mdp.actions[a] for a in policy.argmax(axis=1)]
        live = ~mdp.terminal
        rec.log(
            f"{path}/policy",
            rr.Arrows2D(
                origins=centers[live] + [0.0, 0.22],
                vectors=np.array([ARROW[a] for a in acts])[live],
                colors=[[255, 255, 255, 255]],
                radii=rr.Radius.ui_points(3.0),
            ),
            static=True,
        )


# %% [markdown]
# ## The reviewer's errata: returns, the Gaussian policy, eta, the baseline's update, Algorithm 3


# %%
def diamond_episode(mdp: rl.TabularMDP, policy: np.ndarray, seed: int = 0) -> np.ndarray:
    """The rewards r_1 .. r_T of the first seeded episode (Gymnasium environment) that ends on
    the diamond, following ``policy``: ``rewards[t]`` = r_{t+1}."""
    rng = np.random.default_rng(seed)
    env = TreasureHuntEnv()
    for i in range(100):
        s, _ = env.reset(seed=seed + i)
        rewards, done, term = [], False, False
        while not done:
            s, r, term, trunc, _ = env.step(int(rng.choice(mdp.n_actions, p=policy[s])))
            rewards.append(r)
            done = term or trunc
        if term:
            return np.array(rewards)
    raise RuntimeError("no episode reached the diamond in 100 tries")


def returns_section(book: Checks, mdp: rl.TabularMDP, policy: np.ndarray) -> np.ndarray:
    """Definition 3.5's convention and REINFORCE's 'r_T = 0' against an episode's last reward;
    Algorithm 1's g_t against rl's discounted_returns. Returns the episode's rewards."""
    from rl.reinforce_algorithms import discounted_returns

    book.section("Definition 3.5 and Algorithm 1: the returns of a treasure-hunt episode")
    rewards = diamond_episode(mdp, policy)
    book.show("rewards r_1 .. r_T of an episode to the diamond (pi*)", rewards.tolist())
    book.compare(
        "r_T, the step onto the diamond ('R_{T+k} = 0 for k >= 0'; REINFORCE: 'r_T = 0')",
        float(rewards[-1]),
        0.0,
        note="the convention's k >= 0 zeroes R_T, the episode's last real reward; it should be "
        "k >= 1. The step onto the diamond earns |(2,1) - (2,2)|_1 - 0 = 1 (rl's TreasureHuntEnv), "
        "so REINFORCE's 'we must have r_T = 0' does not hold either",
    )
    T, gamma = len(rewards), mdp.gamma
    r = dict(enumerate(rewards, start=1))  # r_k, k = 1..T
    alg1 = [sum(gamma ** (k - t - 1) * r[k] for k in range(t + 1, T + 1)) for t in range(T)]
    book.compare(
        "Algorithm 1's g_t = sum_{k=t+1}^T gamma^(k-t-1) r_k = rl's discounted_returns",
        bool(np.allclose(alg1, discounted_returns(rewards, gamma))),
        True,
    )
    return rewards


def gaussian_policy_section(book: Checks) -> None:
    """Section 3.2.1's Gaussian policy against rl.policies.GaussianPolicy (d = 2, 2d outputs)."""
    from rl.policies import GaussianPolicy

    book.section("Section 3.2.1: the Gaussian policy (rl.policies.GaussianPolicy, d = 2)")
    gen = torch.Generator().manual_seed(0)
    d = 2
    pi = GaussianPolicy(3, d, hidden=())
    with torch.no_grad():
        for w in pi.h.parameters():
            w.copy_(torch.randn(w.shape, generator=gen))
    obs = torch.tensor([0.5, -1.0, 2.0])
    a, log_pi = pi.act(obs, generator=gen)
    log_pi, h = log_pi.detach(), pi.h(obs).detach()

    def f(x: torch.Tensor) -> torch.Tensor:  # the positive map: softplus, floored at min_std
        return torch.nn.functional.softplus(x) + pi.min_std

    def log_normal(x, mu, sigma):
        return -0.5 * ((x - mu) / sigma) ** 2 - torch.log(sigma) - 0.5 * math.log(2 * math.pi)

    product = float(sum(log_normal(a[i], h[i], f(h[d + i])) for i in range(d)))
    book.compare(
        "log pi(a|s) = sum_{i=1}^d log N(a_i; h_i, f(h_{d+i})^2) (rl's act)",
        float(log_pi),
        product,
        rtol=1e-5,
    )
    half = d // 2  # as printed: the first d/2 outputs are means, the density a d-th power
    printed = float(d * log_normal(a[0], h[0], f(h[half])))
    book.compare(
        "log pi(a|s) as printed: means h_1..h_{d/2}, N(a_i; h_i, f(h_{d/2+i})^2)^d",
        round(float(log_pi), 4),
        round(printed, 4),
        note="h has 2d outputs (Section 5.1.2: four for d = 2): the means are the first d, the "
        "deviations f(h_{d+1}) .. f(h_{2d}), and the density is the product over i = 1..d; the "
        "printed d-th power of one factor ignores a_2 .. a_d",
    )


def visits_monte_carlo(
    mdp: rl.TabularMDP, policy: np.ndarray, n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Mean steps per episode at each state, by simulating n episodes at once (no time limit):
    as run, and with each step also ending the episode with probability 1 - gamma."""
    rng = np.random.default_rng(seed)
    s = rng.choice(mdp.n_states, size=n, p=mdp.initial)
    alive = ~mdp.terminal[s]
    kept = alive.copy()
    visits, kept_visits = np.zeros(mdp.n_states), np.zeros(mdp.n_states)
    while alive.any():
        np.add.at(visits, s[alive], 1.0)
        np.add.at(kept_visits, s[kept], 1.0)
        cum = np.cumsum(policy[s], axis=1)
        a = (rng.random(n)[:, None] > cum).sum(1).clip(max=mdp.n_actions - 1)
        cum = np.cumsum(mdp.transitions[s, a], axis=1)
        s = (rng.random(n)[:, None] > cum).sum(1).clip(max=mdp.n_states - 1)
        alive &= ~mdp.terminal[s]
        kept &= alive & (rng.random(n) < mdp.gamma)
    return visits / n, kept_visits / n


def eta_section(book: Checks, n: int = 20_000) -> None:
    """Definition 3.10's 'average number of steps at s' for gamma < 1, by Monte Carlo."""
    gamma = 0.9
    mdp = rl.treasure_hunt(horizon=None, gamma=gamma)
    pi = rl.uniform_policy(mdp)
    eta, _ = rl.on_policy_distribution(mdp, pi)
    visits, kept = visits_monte_carlo(mdp, pi, n, seed=3)
    s11 = mdp.state_index((1, 1))
    book.compare(
        f"Def. 3.10, gamma = {gamma}: mean steps at (1,1) per episode = eta((1,1)) (3.3)",
        round(float(visits[s11]), 2),
        round(float(eta[s11]), 2),
        rtol=0.05,
        note=f"{n} episodes of the uniform policy spend {visits[s11]:.2f} steps at (1,1); "
        "for gamma < 1, (3.3) counts discounted visits sum_t gamma^t P(S_t = s): the mean number "
        "of steps only for gamma = 1, or if every step also ends the episode with probability "
        f"1 - gamma, the report's reading ({kept[s11]:.2f} steps then)",
    )
    book.compare(
        "  the same, each step also ending the episode with probability 1 - gamma",
        round(float(kept[s11]), 2),
        round(float(eta[s11]), 2),
        rtol=0.05,
    )


def baseline_update_section(book: Checks) -> None:
    """Section 3.2.3's printed value update and Algorithm 2's, one step on a tabular V."""
    from rl.policies import ValueFunction, one_hot

    book.section("Section 3.2.3: REINFORCE's updates")
    g, alpha = 1.0, 0.1

    def error_after(sign: float) -> float:
        V = ValueFunction.tabular(4)  # V(s) = w[s] = 0
        x = one_hot(0, 4)
        value = V(x)
        value.backward()
        with torch.no_grad():
            for w in V.parameters():
                w += sign * alpha * (g - float(value.detach())) * w.grad
            return abs(g - float(V(x)))

    printed, alg2 = error_after(-1.0), error_after(+1.0)
    book.compare(
        "printed w <- w - a_w (g - V) grad V lowers |g - V| (from 1; g = 1, a_w = 0.1)",
        printed < 1.0,
        True,
        note=f"|g - V| goes 1 -> {printed:.2f} (rl.policies.ValueFunction.tabular): with grad L "
        "= -2 (g - V) grad V, descent on L is w + a_w (g - V) grad V, Algorithm 2's sign "
        f"(1 -> {alg2:.2f})",
    )
    book.compare("Algorithm 2's w <- w + a_w A grad V lowers |g - V|", alg2 < 1.0, True)
    mdp = rl.treasure_hunt()
    logits = np.random.default_rng(1).normal(size=(mdp.n_states, mdp.n_actions))
    step = logits + 0.1 * rl.exact_policy_gradient(mdp, logits)
    before = rl.expected_return(mdp, rl.softmax_policy(mdp, logits))
    after = rl.expected_return(mdp, rl.softmax_policy(mdp, step))
    book.compare(
        "'update theta via stochastic gradient descent': theta + a grad J is",
        "stochastic gradient ascent" if after > before else "stochastic gradient descent",
        "stochastic gradient descent",
        note=f"one exact step theta + 0.1 grad J raises J from {before:.3f} to {after:.3f}; "
        "REINFORCE's theta <- theta + a g grad log pi samples that step: gradient ascent, as "
        "Section 3.2.2's update rule says",
    )


def algorithm_3_section(book: Checks, rewards: np.ndarray, gamma: float) -> None:
    """Algorithm 3's g_k with its rewards stored as r_{t,k}, t = 0..T-1."""
    from rl.reinforce_algorithms import discounted_returns

    book.section("Section 3.2.4: Algorithm 3 (synchronous data collection)")
    T = len(rewards)
    stored = dict(enumerate(rewards))  # r_{t,k} for t = 0..T-1: the reward of a_{t,k}
    printed = sum(gamma ** (l - 1) * stored.get(l, 0.0) for l in range(1, T + 1))  # r_T: absent
    book.compare(
        "Algorithm 3's g at t = 0, sum_{l=t+1}^T gamma^(l-t-1) r_{l,k}, r_{t,k} stored t = 0..T-1",
        float(discounted_returns(rewards, gamma)[0]),
        float(printed),
        note=f"on the treasure-hunt episode of Definition 3.5's row (rewards "
        f"{rewards.tolist()}) the sum skips r_{{0,k}}, the "
        "reward of a_{0,k}, and reads r_{T,k}, which was never stored: off by one. With rewards "
        "received at t = 0..T-1 it is sum_{l=t}^{T-1} gamma^(l-t) r_{l,k} (rl's discounted_returns)",
    )
    book.show(
        "text slip, Figure 3.4's caption",
        "'the agent then sequentially decides on rewards for each environment': on actions",
    )


# %% [markdown]
# ## Section 3.2.3: REINFORCE and REINFORCE with baseline, trained


# %%
def training_section(book: Checks, cartpole_steps: int = 20_000) -> dict:
    """Section 3.2.3: Algorithms 1 and 2 on the treasure hunt and on CartPole (seconds).

    Returns ``{name: rl.reinforce_algorithms.History}`` for the recording. The treasure hunt uses
    ``actions="adjacent"`` and the tabular softmax (one-hot input, no hidden layer), SGD and the
    per-step updates as printed; CartPole a 32-unit MLP, Adam and the summed one-step form.
    """
    import gymnasium as gym

    from rl.policies import SoftmaxPolicy, ValueFunction

    torch.set_num_threads(1)
    book.section("Section 3.2.3: REINFORCE and REINFORCE with baseline, trained")
    adj = rl.treasure_hunt(actions="adjacent")
    _, best = rl.policy_iteration(adj)
    live = ~adj.terminal
    curves = {}
    for name, baseline in (("treasure_hunt/reinforce", False), ("treasure_hunt/baseline", True)):
        env = TreasureHuntEnv(actions="adjacent")
        policy = SoftmaxPolicy.tabular(4, 4)
        kw = dict(n_episodes=300, gamma=1.0, seed=1)
        if baseline:
            h = rl.reinforce_with_baseline(
                env, policy, ValueFunction.tabular(4), lr_policy=0.05, lr_value=0.1, **kw
            )
        else:
            h = rl.reinforce(env, policy, lr=0.05, **kw)
        learned = rl.softmax_policy(adj, policy.table())
        book.compare(
            f"{name}: greedy policy after 300 episodes = policy iteration's",
            bool((learned[live].argmax(1) == best[live].argmax(1)).all()),
            True,
        )
        book.show(
            f"{name}: mean return, last 50 episodes",
            round(float(np.mean(h.episode_returns[-50:])), 3),
        )
        curves[name] = h
    for name, baseline in (("cartpole/reinforce", False), ("cartpole/baseline", True)):
        torch.manual_seed(0)
        env = gym.make("CartPole-v1")
        policy = SoftmaxPolicy(4, 2, hidden=(32,))
        kw = dict(
            n_episodes=10**6,
            max_env_steps=cartpole_steps,
            gamma=0.99,
            seed=0,
            optimizer="adam",
            update="episode",
        )
        if baseline:
            h = rl.reinforce_with_baseline(
                env, policy, ValueFunction(4, hidden=(32,)), lr_policy=0.01, lr_value=0.03, **kw
            )
        else:
            h = rl.reinforce(env, policy, lr=0.01, **kw)
        book.show(
            f"{name}: best mean return over 20 episodes in {h.env_steps} steps",
            round(h.best_mean(20), 1),
        )
        curves[name] = h
    return curves


# %% [markdown]
# ## The recording (`runs/chapter3.rrd`)


# %%
CURVE_COLOURS = {"reinforce": series_colour(0), "baseline": series_colour(1)}
CURVE_LABELS = {"reinforce": "REINFORCE (Alg. 1)", "baseline": "with baseline (Alg. 2)"}


def write_recording(
    path: Path, panels: dict, history: np.ndarray, states: list, curves: dict | None = None
) -> Path:
    """``runs/chapter3.rrd``: Figure 3.3's three grids in one view, value iteration's sweeps and
    the REINFORCE learning curves as static titled plots (so every panel shows on any timeline),
    one colour per algorithm in both training plots, and the description panel."""
    import rerun.blueprint as rrb

    n = len(panels)
    k = np.arange(len(history))
    vi_plot = Plot(
        "value_iteration",
        x_range=(0, max(len(history) - 1, 1)),
        y_range=(float(history.min()) - 0.5, float(history.max()) + 0.5),
        x_label="value-iteration sweep k",
        y_label="v_k(s)",
        legend_width=1.2,
    )
    training = {}
    for task, title in (("treasure_hunt", "treasure hunt"), ("cartpole", "CartPole-v1")):
        runs = {
            name.split("/")[1]: h for name, h in (curves or {}).items() if name.startswith(task)
        }
        if not runs:
            continue
        means = {a: h.running_mean(20) for a, h in runs.items()}
        lo = min(float(m.min()) for m in means.values())
        hi = max(float(m.max()) for m in means.values())
        episodes = max(len(m) for m in means.values())
        plot = Plot(
            f"training/{task}",
            x_range=(1, max(episodes, 2)),
            y_range=(lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9)),
            x_label="training episode",
            y_label=f"{title}: mean return, last 20 episodes",
            legend_width=1.8,
        )
        training[task] = (plot, means)
    blueprint = figure_blueprint(
        rrb.Vertical(
            rrb.Spatial2DView(
                origin="/figure_3_3",
                name="Figure 3.3: treasure-hunt values v(s) (gamma = 1)",
                visual_bounds=rrb.VisualBounds2D(
                    x_range=[0.35, 0.65 + PANEL_STEP * (n - 1) + 2], y_range=[-0.15, 2.6]
                ),
            ),
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/value_iteration",
                    name="value iteration",
                    visual_bounds=vi_plot.bounds(),
                ),
                *(
                    rrb.Spatial2DView(
                        origin=f"/training/{task}",
                        name=f"REINFORCE, {task.replace('_', ' ')}",
                        visual_bounds=plot.bounds(),
                    )
                    for task, (plot, _) in training.items()
                ),
            ),
            row_shares=[1, 1],
        ),
        main_share=4.0,
    )
    rec = start_recording("gibbs_marl_chapter3", path, blueprint)
    import rerun as rr

    for i, (name, (title, mdp, v, policy)) in enumerate(panels.items()):
        rec.log(
            f"figure_3_3/{name}",
            rr.Transform3D(translation=[PANEL_STEP * i, 0.0, 0.0]),
            static=True,
        )
        log_grid(rec, f"figure_3_3/{name}", mdp, v, policy, title)
    vi_plot.log_axes(rec)
    for s, label in enumerate(states):
        vi_plot.log_line(  # widths fall so that equal curves ((1,2) and (2,1) under pi*) both show
            rec,
            f"{label[0]}{label[1]}",
            k,
            history[:, s],
            series_colour(4 + s),
            f"v_k{label}",
            width=3.5 - 0.75 * s,
        )
    vi_plot.log_legend(rec)
    for _task, (plot, means) in training.items():
        plot.log_axes(rec)
        for algorithm, mean in means.items():
            episodes = np.arange(1, len(mean) + 1)
            plot.log_line(
                rec, algorithm, episodes, mean, CURVE_COLOURS[algorithm], CURVE_LABELS[algorithm]
            )
        plot.log_legend(rec)
    log_description(rec, DESCRIPTION)
    rec.flush()
    rec.disconnect()
    return path


DESCRIPTION = """# Chapter 3: the treasure hunt

**Figure 3.3** (top, Example 3.2): the value v(s) of each cell of the 2 x 2 grid, green for
positive and red for negative. Left: the uniform policy with gamma = 1 solved as the report does
(the infinite-horizon equation 3.1); middle: the same policy on the 10-step task that Example 3.1
actually poses; right: the optimal policy from policy iteration, its greedy action as an arrow.
The start is (1,1), the pit (1,2), the diamond (2,2).

Bottom left: value iteration's v_k(s) for each state, sweep by sweep (Section 3.2); v*(1,2) and
v*(2,1) are equal, so those two curves overlap (the wider one drawn beneath).
Bottom middle and right: REINFORCE (Algorithm 1) and REINFORCE with baseline (Algorithm 2),
the mean return over the last 20 episodes, on the treasure hunt and on CartPole-v1 (Section 3.2.3);
each algorithm keeps its colour in both plots.
"""


# %% [markdown]
# ## Run the chapter: Examples 3.1-3.2, Sections 3.2-3.2.3


# %%
def main(
    rrd_path: str | Path | None = None, mc_episodes: int = 4000, cartpole_steps: int = 20_000
) -> Checks:
    book = Checks("Chapter 3")
    mdp = rl.treasure_hunt()  # Example 3.1, fixed actions, gamma = 1, horizon 10
    adj = rl.treasure_hunt(actions="adjacent")
    s11, s12, s21, s22 = (mdp.state_index(s) for s in [(1, 1), (1, 2), (2, 1), (2, 2)])
    up, down, left, right = (mdp.action_index(a) for a in ["up", "down", "left", "right"])
    T, R = mdp.transitions, mdp.rewards

    book.section("Example 3.1: the drunk treasure hunter")
    book.compare("R((2,1), down, (1,1))", float(R[s11, down, s21]), 1.0)
    # The report's line |-1| + |-1| - |0| + |-1| read as printed is 1 + 1 - 0 + 1 = 3; the reward
    # rl computes is ||(1,1) - (2,2)||_1 - ||(2,1) - (2,2)||_1, the same sum with its brackets.
    book.compare(
        "that sum as printed, |-1| + |-1| - |0| + |-1|",
        l1_distance((1, 1), DIAMOND) - l1_distance((2, 1), DIAMOND),
        3,
        note="brackets missing: |-1| + |-1| - (|0| + |-1|) = 2 - 1 = 1 (rl.treasure_hunt's "
        "reward); read as printed the line is 3, but the result 1 is right",
    )
    book.compare("T((2,1) | (1,1), down)", float(T[s11, down, s21]), 0.8)
    book.compare("T((1,2) | (1,1), down)  (stumbling)", float(T[s11, down, s12]), 0.2)
    book.compare("T((1,1) | (1,1), up)  (fixed actions: off the grid)", float(T[s11, up, s11]), 1.0)
    rows_ok = bool(
        np.allclose(T.sum(axis=2), 1) and np.allclose(adj.transitions.sum(2)[adj.available], 1)
    )
    book.compare("every row of T sums to 1 (both action conventions)", rows_ok, True)
    used = adj.transitions[adj.available]
    book.compare(
        "T(s'|s,a) over s' lies in",
        "[0, 1]" if used.min() == 0 else "(0, 1)",
        "(0, 1)",
        note="T(s'|s,a) = 0 for the diagonal cell and for s itself (adjacent actions) and "
        "T = 1 off the grid (fixed actions): T is in [0, 1], still a distribution",
    )
    names = [[adj.actions[a] for a in np.flatnonzero(adj.available[s])] for s in range(4)]
    book.compare(
        "A((1,1)), A((1,2)), A((2,1)), A((2,2))",
        names,
        [["down", "right"], ["down", "left"], ["up", "right"], ["up", "left"]],
    )

    book.section("Example 3.2: the uniform policy, gamma = 1 (fixed actions)")
    pi_u = rl.uniform_policy(mdp)
    M, b = rl.bellman_linear_system(mdp, pi_u)
    book.compare("v11 equation: constant", float(b[s11]), -1.0)
    book.compare(
        "v11 equation: coefficients of v11, v21, v12",
        M[s11, [s11, s21, s12]].tolist(),
        [0.5, 0.25, 0.25],
    )
    book.compare("v12 equation: constant", float(b[s12]), -5 / 2)
    book.compare(
        "v12 equation: coefficients of v12, v11, v22",
        M[s12, [s12, s11, s22]].tolist(),
        [0.5, 0.25, 0.25],
    )
    book.compare("v21 equation: constant", float(b[s21]), 0.0)
    book.compare(
        "v21 equation: coefficients of v21, v11, v22",
        M[s21, [s21, s11, s22]].tolist(),
        [0.5, 0.25, 0.25],
    )
    v_u = rl.policy_evaluation(mdp, pi_u)
    v_it = rl.policy_evaluation(mdp, pi_u, method="iterative")
    for s, want in zip([s11, s12, s21, s22], [-9.0, -19 / 2, -9 / 2, 0.0], strict=True):
        book.compare(f"v_pi({mdp.states[s]})  (Bellman's equation 3.1)", float(v_u[s]), want)
    book.compare(
        "iterative policy evaluation agrees", bool(np.allclose(v_it, v_u, atol=1e-8)), True
    )
    P1 = rl.k_step_transition(mdp, pi_u, 1)
    book.compare("chance of staying in the pit under pi", float(P1[s12, s12]), 0.5)
    v10 = rl.finite_horizon_values(mdp, pi_u)
    for s, want in zip([s11, s12, s21], [-9.0, -19 / 2, -9 / 2], strict=True):
        book.compare(
            f"v_pi({mdp.states[s]}) of the 10-step task",
            float(v10[s]),
            want,
            rtol=1e-3,
            note="Example 3.1 ends the episode after 10 steps; Example 3.2 solves the "
            "infinite-horizon equation (3.1), whose values are right for that problem "
            "but not for the treasure hunt as posed"
            if s == s11
            else "",
        )
    mc10, se10 = monte_carlo(TreasureHuntEnv(), pi_u, mc_episodes, seed=0)
    mc_inf, se_inf = monte_carlo(TreasureHuntEnv(horizon=None), pi_u, mc_episodes, seed=10**6)
    book.show(
        f"Monte Carlo v(1,1), 10 steps ({mc_episodes} episodes)", f"{mc10:.3f} ± {2 * se10:.3f}"
    )
    book.show(
        f"Monte Carlo v(1,1), no time limit ({mc_episodes})", f"{mc_inf:.3f} ± {2 * se_inf:.3f}"
    )
    v_adj = rl.policy_evaluation(adj, rl.uniform_policy(adj))
    book.show("uniform policy over A(s) (adjacent actions): v", np.round(v_adj, 4).tolist())
    q_u = rl.action_values(mdp, v_u)
    book.compare("Lemma 3.1: v = sum_a pi q", bool(np.allclose((pi_u * q_u).sum(1), v_u)), True)
    wrong_q = mdp.expected_rewards + mdp.gamma * v_u[:, None]  # Lemma 3.2's last line, as printed
    book.compare(
        "Lemma 3.2 last line: q((1,1), down)",
        float(q_u[s11, down]),
        float(wrong_q[s11, down]),
        note="the last line prints gamma v_pi(s); it must be gamma v_pi(s') (as in the line "
        "above it): sum_s' T (R + gamma v(s')) gives -5.7, the printed form gives -9.2",
    )

    v_pi_star, pi_pi = rl.policy_iteration(mdp)
    rewards = returns_section(book, mdp, pi_pi)

    book.section("Section 3.2: optimal policy of the treasure hunt (gamma = 1)")
    v_vi_star, pi_vi = rl.value_iteration(mdp)
    acts = [mdp.actions[a] for a in pi_pi.argmax(axis=1)]
    for s in range(3):
        book.show(f"policy iteration: pi*({mdp.states[s]}), v*", f"{acts[s]:<6} {v_pi_star[s]:.4g}")
    book.compare(
        "value iteration gives the same policy", [mdp.actions[a] for a in pi_vi.argmax(1)], acts
    )
    book.compare("value iteration gives the same v*", bool(np.allclose(v_vi_star, v_pi_star)), True)
    book.show(
        "10-step value of that policy at (1,1)", float(rl.finite_horizon_values(mdp, pi_pi)[0])
    )
    book.show(
        "note",
        "with gamma = 1 'up' at (1,1) (stay put, reward 0) ties with 'down' in q*; the "
        "greedy step breaks the tie towards the diamond",
    )
    book.compare(
        "the report's improvement rule: argmax_a T(s*|(1,1), a), s* = argmax v",
        "undefined" if np.all(T[s11, :, int(np.argmax(v_u))] == 0) else "defined",
        "defined",
        note="Section 3.2 describes improvement as choosing the action that maximises "
        "T(s'|s,a) for the best-valued s'; from (1,1) no action reaches the diamond (2,2) in one "
        "step, so the rule cannot choose. Policy iteration's improvement is argmax_a q(s,a)",
    )

    gaussian_policy_section(book)

    book.section("Section 3.2.2: on-policy distribution and the policy gradient theorem")
    eta, mu = rl.on_policy_distribution(mdp, pi_u)
    book.show("eta (expected visits, Definition 3.10)", np.round(eta, 4).tolist())
    book.show("mu (Definition 3.11)", np.round(mu, 4).tolist())
    book.show("sum eta = expected episode length (gamma = 1)", float(eta.sum()))
    logits = np.random.default_rng(0).normal(size=(4, 4))
    g = rl.exact_policy_gradient(mdp, logits)
    g_auto = autograd_gradient(mdp, logits)
    book.compare(
        "Theorem 3.1 gradient = autograd of lambda^T v",
        bool(np.allclose(g, g_auto, atol=1e-10)),
        True,
    )
    eta_l, _ = rl.on_policy_distribution(mdp, rl.softmax_policy(mdp, logits))
    g_mu = rl.exact_policy_gradient(mdp, logits, normalise=True)
    book.compare(
        "mu-form x sum eta = grad J (the 'proportional to')",
        bool(np.allclose(g_mu * eta_l.sum(), g_auto, atol=1e-10)),
        True,
    )
    book.show("the constant sum eta at these logits", round(float(eta_l.sum()), 4))
    eta_section(book)
    baseline_update_section(book)
    algorithm_3_section(book, rewards, mdp.gamma)

    rrd = Path(rrd_path) if rrd_path is not None else runs_dir() / "chapter3.rrd"
    panels = {
        "uniform": ("uniform policy (Example 3.2)", mdp, v_u, None),
        "uniform_10_steps": ("uniform policy, 10-step task", mdp, v10, None),
        "optimal": ("optimal policy (policy iteration)", mdp, v_pi_star, pi_pi),
    }
    curves = training_section(book, cartpole_steps)
    write_recording(rrd, panels, value_iteration_history(mdp, 40), mdp.states, curves)
    print(f"\nwrote {rrd}")
    book.summary()
    return book


# %%
if __name__ == "__main__":
    main()
