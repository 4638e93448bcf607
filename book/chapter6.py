"""Chapter 6 — Experiments: the metrics, the classical reference rows and our learned rows of Tables 6.1-6.2.

Run ``python -m book.chapter6``. It checks Section 6.1's target motion (read literally and with
VMAS's drag), Definitions 6.1 (success rate) and 6.2 (flocking order) on small cases worked by hand
(and where 6.2 divides by zero), checks the report's reading of its own Table 6.2, runs the two
classical controllers (Reynolds; Olfati-Saber with obstacle avoidance) through the same simulator
on the report's seven (robots, obstacles) configurations, and evaluates our learned methods from the
checkpoints shipped in ``results/`` (the simple method and PPO-AA with the report's constants and
with ours, PPO-AA with a centralised critic, and Reynolds with a learned residual correction),
printing success rate, flocking order, cohesion and tracking distance (with 95 % intervals, and
▲ / ▼ where a row beats or trails Reynolds on the same episodes) beside the report's PPO-AA and
simple-method rows. It then records our PPO-AA flocking with
30 robots among 50 obstacles (``runs/chapter6_flock.rrd``, Figure 6.2's view) and draws the shipped
runs' learning curves (``runs/figure_6_1.rrd``, Figure 6.1's counterpart, from results/*/metrics.csv). ``--episodes`` sets
the episodes per configuration (the report uses 10; the default here is 2 so that the script runs
in about a minute on a laptop CPU); ``--all-seeds`` pools every shipped training seed. The full
tables, 20 episodes and every seed, are ``python -m flocking.tables --episodes 20`` (``results/tables.txt``).
"""

# %%
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from book.common import Checks, cli_args, runs_dir
from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.evaluation import EVALUATION_SEED, REPORT_TABLES, evaluate_controllers, format_table
from flocking.metrics import flocking_order, success_rate

# %% [markdown]
# ## Definitions 6.1 and 6.2: success rate and flocking order


# %%
def definitions(book: Checks) -> None:
    """Definitions 6.1 and 6.2 on configurations worked by hand."""
    book.section("Definitions 6.1 and 6.2")
    one_crash = torch.zeros(1, 5, dtype=torch.bool)
    one_crash[0, 2] = True
    book.compare(
        "Phi_s, 5 robots, one collides (Def. 6.1)", float(success_rate(one_crash)), 0.8, rtol=1e-6
    )
    aligned = torch.tensor([[[[1.0, 0.0], [2.0, 0.0], [0.5, 0.0]]]])
    everyone = ~torch.eye(3, dtype=torch.bool).expand(1, 1, 3, 3)
    book.compare(
        "Phi_order, all headings equal (Def. 6.2)", float(flocking_order(aligned, everyone)), 1.0
    )
    opposed = torch.tensor([[[[1.0, 0.0], [-1.0, 0.0]]]])
    pair = ~torch.eye(2, dtype=torch.bool).expand(1, 1, 2, 2)
    book.compare(
        "Phi_order, two robots head-on", float(flocking_order(opposed, pair)), -1.0, rtol=1e-6
    )
    right_angle = torch.tensor([[[[1.0, 0.0], [0.0, 3.0]]]])
    book.compare(
        "Phi_order, at right angles (cos 90° = 0)", float(flocking_order(right_angle, pair)), 0.0
    )
    # A third robot far from the pair: N_3 is empty. As printed, 1/|N_3| sum over N_3 is 0/0.
    trio = torch.tensor([[[[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]]])
    two = torch.zeros(1, 1, 3, 3, dtype=torch.bool)
    two[..., 0, 1] = two[..., 1, 0] = True
    v = trio[0, 0].numpy().astype(np.float64)
    cos = v @ v.T / np.outer(np.linalg.norm(v, axis=1), np.linalg.norm(v, axis=1))
    nb = two[0, 0].numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        per_robot = (cos * nb).sum(1) / nb.sum(1)  # 1/|N_i| sum_{j in N_i}, as printed
    printed = float(per_robot.mean())
    exclude = float(flocking_order(trio, two))
    zero = float(flocking_order(trio, two, isolated="zero"))
    book.compare(
        "Phi_order (Def. 6.2), one robot with no neighbour: the code vs as printed",
        round(exclude, 6),
        printed,
        note=f"|N_i,t| = 0 makes 1/|N_i,t| sum_(j in N_i,t) 0/0 (printed: {printed}); the "
        f"definition needs a convention: flocking_order leaves such robots out ({exclude:.4f}, "
        f"the default) or counts them as 0 (isolated='zero': {zero:.4f})",
    )


# %%
def table_6_2_reading(book: Checks) -> None:
    """Section 6.2 reads Table 6.2 as 'one robot always crashes'."""
    book.section("Section 6.2's reading of Table 6.2 (simple method)")
    simple = REPORT_TABLES["Simple method (report)"]
    for n, o in REPORT_CONFIGURATIONS:
        _, success = simple[n, o]
        book.compare(
            f"({n} robots, {o} obstacles): success rate = (n - 1) / n, one crash",
            success[0],
            round((n - 1) / n, 2),
        )


# %% [markdown]
# ## Section 6.1: the target's motion


# %%
def target_path(config: FlockingConfig, steps: int, drag: float | None = None) -> np.ndarray:
    """The target's x after each of ``steps`` steps under ``config.target_acceleration``, by
    flocking.config's integrator (``drag``, by default ``config.drag``, once per step, then
    ``substeps`` semi-implicit Euler substeps), without the arena's walls: ``[steps]``."""
    a = config.target_acceleration[0]
    h, keep = config.dt / config.substeps, 1.0 - (config.drag if drag is None else drag)
    x, v, out = config.target_start[0], 0.0, np.empty(steps)
    for t in range(steps):
        v *= keep
        for _ in range(config.substeps):
            v += a * h
            x += v * h
        out[t] = x
    return out


def target_section(book: Checks) -> None:
    """Section 6.1: 'accelerates with acceleration (0.2, 0) at every time step', read literally
    (no drag) and as flocking.config reads it (VMAS's drag)."""
    from flocking.world import World

    book.section("Section 6.1: the target 'accelerates with (0.2, 0) at every time step'")
    cfg = FlockingConfig(n_agents=1, n_obstacles=0)
    T, edge = cfg.episode_length, cfg.arena_half_size
    with_drag = target_path(cfg, T)
    world = World(cfg, n_envs=1, generator=torch.Generator().manual_seed(0))
    for _ in range(T):
        world.step(torch.zeros(1, 1, 2))
    book.compare(
        f"target x after T = {T} steps with drag: the integrator here = flocking.world's",
        round(float(with_drag[-1]), 4),
        round(float(world.target_pos[0, 0]), 4),
    )
    literal = target_path(cfg, T, drag=0.0)
    left = int(np.argmax(literal > edge)) + 1 if (literal > edge).any() else None
    book.compare(
        f"read literally (no drag): the target stays in the arena |x| <= {edge} for T = {T} steps",
        left is None,
        True,
        note=f"with no drag it passes x = {edge} after {left} steps (x about 0.5 a (t dt)^2 = 0.001 t^2); "
        f"flocking.config drives it through VMAS's drag {cfg.drag}, so it settles at "
        f"{cfg.terminal_speed(0.2):.2f} m/s and reaches x = {with_drag[-1]:.2f} in T steps",
    )


# %% [markdown]
# ## Tables 6.1-6.2: the classical controllers and our learned methods


# %%
def controllers(book: Checks, episodes: int, steps: int | None, seed: int) -> list:
    book.section(
        f"Classical controllers on the report's configurations ({episodes} episode(s) each)"
    )
    results = evaluate_controllers(episodes=episodes, steps=steps, seed=seed, verbose=False)
    print(format_table(results))
    worst = min(r.success_mean for r in results)
    book.show("lowest success rate of a classical controller", worst)
    return results


def learned(
    book: Checks,
    episodes: int,
    steps: int | None,
    seed: int,
    all_seeds: bool,
    reference: list | None = None,
) -> None:
    """Our learned rows, evaluated now from the checkpoints shipped in results/, each compared
    with Reynolds on the same episodes (``reference``: the controllers' rows) where given."""
    from flocking.evaluation import compare
    from flocking.tables import METHODS, RESULTS, evaluate_runs

    book.section(
        f"Our learned methods, from the shipped checkpoints in results/ ({episodes} episode(s) each)"
    )
    methods = METHODS if all_seeds else tuple(replace(m, seeds=m.seeds[:1]) for m in METHODS)
    missing = [
        m.run_name(s) for m in methods for s in m.seeds if not (RESULTS / m.run_name(s)).exists()
    ]
    if missing:
        print(f"no shipped checkpoints for {missing}: run python -m flocking.tables --train --ship")
        return
    rows, notes = evaluate_runs(methods, RESULTS, episodes=episodes, seed=seed, steps=steps)
    reynolds = [r for r in reference or [] if r.method == "Reynolds"]
    print(format_table(compare(reynolds + rows), notes=notes))
    if not all_seeds:
        print("(first training seed of each method; --all-seeds pools every shipped seed)")
    best = max(r.success_mean for r in rows if r.method.startswith("PPO-AA (ours, tuned)"))
    book.show("best success rate of our PPO-AA on a configuration", best)
    path = flock_recording(runs_dir() / "chapter6_flock.rrd", min(steps or 300, 300), seed)
    print(f"recording of our PPO-AA with 30 robots among 50 obstacles: {path}")
    curves = learning_curves_recording(runs_dir() / "figure_6_1.rrd")
    print(f"learning curves of the shipped runs (Figure 6.1): {curves}")


# %% [markdown]
# ## Figures 6.2 and 6.1: a flock, and the learning curves


# %%
def flock_recording(path: Path, steps: int = 300, seed: int = EVALUATION_SEED) -> Path:
    """Figure 6.2's counterpart: our PPO-AA (tuned, first seed, from results/) with 30 robots
    among 50 obstacles, one evaluation episode, written to ``path``."""
    from flocking.evaluate import actor_for_run
    from flocking.render import record_episode
    from flocking.tables import METHODS, RESULTS

    method = next(m for m in METHODS if m.name == "PPO-AA (ours, tuned)")
    run = RESULTS / method.run_name(method.seeds[0])
    if not (run / "policy.pt").exists():
        raise FileNotFoundError(f"no shipped checkpoint {run}: python -m flocking.tables --train")
    actor, _ = actor_for_run(run)
    return record_episode(
        path,
        actor,
        FlockingConfig(n_agents=30, n_obstacles=50),
        steps=steps,
        seed=seed,
        note=f"Controller: our PPO-AA (tuned coefficients), the checkpoint `results/{run.name}`.",
    )


def _metrics_csv(path: Path) -> dict[str, np.ndarray]:
    """A run's ``metrics.csv`` as columns of floats (empty cells and 'nan' are NaN)."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [
        [float(x) if x not in ("", "nan") else np.nan for x in line.split(",")]
        for line in lines[1:]
    ]
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


Curves = dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]


def learning_curves(results: Path) -> dict[str, tuple[int, Curves]]:
    """Per method: how many shipped seeds it has and, per training configuration (robots,
    obstacles), the agent steps and mean episode return at each logged iteration, averaged over
    those seeds (cut to the shortest run)."""
    from flocking.tables import METHODS

    out: dict[str, tuple[int, Curves]] = {}
    for method in METHODS:
        runs = [results / method.run_name(s) / "metrics.csv" for s in method.seeds]
        runs = [r for r in runs if r.exists()]
        if not runs:
            continue
        tables = [_metrics_csv(r) for r in runs]
        curves: Curves = {}
        for n, o in method.train_on:
            per_seed = []
            for t in tables:
                keep = (t["robots"] == n) & (t["obstacles"] == o) & np.isfinite(t["mean_return"])
                per_seed.append((t["agent_steps"][keep], t["mean_return"][keep]))
            length = min(len(x) for x, _ in per_seed)
            steps = per_seed[0][0][:length]
            mean = np.mean([r[:length] for _, r in per_seed], axis=0)
            curves[n, o] = (steps, mean)
        out[method.name] = (len(runs), curves)
    return out


FIGURE_6_1 = """# Figure 6.1: learning curves

The report's Figure 6.1 (Section 6.2): the mean total return of training episodes over training,
for each training configuration; the right-hand plots are 30 robots among 50 obstacles, as in the
report. Here: the runs shipped in `results/` (one shared policy per run, trained on 10 robots /
20 obstacles and 30 / 50 in turn), each curve the mean over a method's seeds.

- **top**: the simple method (Section 5.1's reward), with the report's constants and ours;
- **bottom**: PPO-AA (Section 5.2's Gibbs energies as reward), with the report's coefficients,
  ours, and ours with a centralised critic.

The two rows are different rewards, and so are the report's coefficients and ours within a
row: compare a curve's shape and where it levels off, not heights across methods. Each method
keeps its colour in every plot. x: environment steps of all robots (millions).
"""


def learning_curves_recording(path: Path, results: Path | None = None) -> Path:
    """Figure 6.1's counterpart from the shipped runs' ``metrics.csv``: a 2 x 2 grid of titled
    plots (row: reward scheme; column: training configuration), one colour per method."""
    import rerun.blueprint as rrb

    from flocking.render import (
        Plot,
        figure_blueprint,
        log_description,
        plots_bounds,
        series_colour,
        start_recording,
    )
    from flocking.tables import METHODS, RESULTS, TRAIN_CONFIGURATIONS

    curves = learning_curves(RESULTS if results is None else results)
    if not curves:
        raise FileNotFoundError(f"no metrics.csv under {results or RESULTS}")
    colours = {m.name: series_colour(i) for i, m in enumerate(METHODS)}
    rows = {"simple": "simple method", "gibbs": "PPO-AA"}
    plots = []
    for r, (scheme, title) in enumerate(rows.items()):
        names = [m for m in curves if m.lower().startswith(title.lower())]
        for c, (n, o) in enumerate(TRAIN_CONFIGURATIONS):
            series = [curves[m][1][n, o] for m in names if (n, o) in curves[m][1]]
            if not series:
                continue
            lo = min(float(np.min(y)) for _, y in series)
            hi = max(float(np.max(y)) for _, y in series)
            x_hi = max(float(np.max(x)) for c in curves.values() for x, _ in c[1].values()) / 1e6
            pad = 0.06 * (hi - lo) + 1e-9
            plot = Plot(
                f"figure_6_1/{scheme}_{n}_{o}",
                x_range=(0.0, x_hi),
                y_range=(lo - pad, hi + pad),
                x_label="agent steps (millions)",
                y_label=f"{title}: mean episode return, {n} robots / {o} obstacles",
                legend_width=2.9 if c == len(TRAIN_CONFIGURATIONS) - 1 else 0.4,
                offset=(6.0 * c, 4.0 * r),
            )
            plots.append((plot, names, (n, o)))
    blueprint = figure_blueprint(
        rrb.Spatial2DView(
            origin="/figure_6_1",
            name="Figure 6.1: mean episode return over training (shipped runs)",
            visual_bounds=plots_bounds([p for p, *_ in plots]),
        ),
        main_share=3.0,
    )
    rec = start_recording("gibbs_marl_figure_6_1", path, blueprint)
    for plot, names, config in plots:
        plot.log_axes(rec)
        for name in names:
            seeds, per_config = curves[name]
            steps, mean = per_config[config]
            short = name.replace("Simple method ", "").replace("PPO-AA ", "")
            label = f"{short}, mean of {seeds} seeds" if seeds > 1 else f"{short}, 1 seed"
            slug = METHODS[[m.name for m in METHODS].index(name)].run_name(0)[:-3]
            plot.log_line(rec, slug, steps / 1e6, mean, colours[name], label)
        if plot.legend_width > 1:
            plot.log_legend(rec)
    log_description(rec, FIGURE_6_1)
    rec.flush()
    rec.disconnect()
    return Path(path)


# %% [markdown]
# ## Run the chapter


# %%
def main(argv: list[str] | None = None) -> Checks:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2, help="episodes per configuration")
    parser.add_argument("--steps", type=int, default=None, help="steps per episode (default T)")
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED)
    parser.add_argument("--all-seeds", action="store_true", help="every shipped training seed")
    args = parser.parse_args(cli_args(argv))
    book = Checks("Chapter 6")
    definitions(book)
    table_6_2_reading(book)
    target_section(book)
    reference = controllers(book, args.episodes, args.steps, args.seed)
    learned(book, args.episodes, args.steps, args.seed, args.all_seeds, reference)
    print()
    book.summary()
    return book


# %%
if __name__ == "__main__":
    main()
