"""Chapter 6 — Experiments: the metrics, the classical reference rows and our learned rows of Tables 6.1-6.2.

Run ``python -m book.chapter6``. It checks Definitions 6.1 (success rate) and 6.2 (flocking order)
on small cases worked by hand, checks the report's reading of its own Table 6.2, runs the two
classical controllers (Reynolds; Olfati-Saber with obstacle avoidance) through the same simulator
on the report's seven (robots, obstacles) configurations, and evaluates our learned methods from the
checkpoints shipped in ``results/`` (the simple method and PPO-AA with the report's constants and
with ours, PPO-AA with a centralised critic), printing success rate, flocking order and tracking
distance beside the report's PPO-AA and simple-method rows. It then records our PPO-AA flocking with
30 robots among 50 obstacles (``runs/chapter6_flock.rrd``, Figure 6.2's view). ``--episodes`` sets
the episodes per configuration (the report uses 10; the default here is 2 so that the script runs
in about a minute on a laptop CPU); ``--all-seeds`` pools every shipped training seed. The full
tables, 10 episodes and every seed, are ``python -m flocking.tables`` (``results/tables.txt``).
"""

from __future__ import annotations

import argparse

import torch

from book.common import Checks, cli_args, runs_dir
from flocking.config import REPORT_CONFIGURATIONS
from flocking.evaluation import EVALUATION_SEED, REPORT_TABLES, evaluate_controllers, format_table
from flocking.metrics import flocking_order, success_rate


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


def controllers(book: Checks, episodes: int, steps: int | None, seed: int) -> None:
    book.section(
        f"Classical controllers on the report's configurations ({episodes} episode(s) each)"
    )
    results = evaluate_controllers(episodes=episodes, steps=steps, seed=seed, verbose=False)
    print(format_table(results))
    worst = min(r.success_mean for r in results)
    book.show("lowest success rate of a classical controller", worst)


def learned(book: Checks, episodes: int, steps: int | None, seed: int, all_seeds: bool) -> None:
    """Our learned rows, evaluated now from the checkpoints shipped in results/."""
    from dataclasses import replace

    from flocking.config import FlockingConfig
    from flocking.evaluate import actor_for_run
    from flocking.render import record_episode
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
    print(format_table(rows, notes=notes))
    if not all_seeds:
        print("(first training seed of each method; --all-seeds pools every shipped seed)")
    best = max(r.success_mean for r in rows if r.method.startswith("PPO-AA (ours, tuned)"))
    book.show("best success rate of our PPO-AA on a configuration", best)
    run = RESULTS / METHODS[3].run_name(METHODS[3].seeds[0])
    actor, _ = actor_for_run(run)
    path = record_episode(
        runs_dir() / "chapter6_flock.rrd",
        actor,
        FlockingConfig(n_agents=30, n_obstacles=50),
        steps=min(steps or 300, 300),
        seed=seed,
    )
    print(f"recording of our PPO-AA with 30 robots among 50 obstacles: {path}")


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
    controllers(book, args.episodes, args.steps, args.seed)
    learned(book, args.episodes, args.steps, args.seed, args.all_seeds)
    print()
    book.summary()
    return book


if __name__ == "__main__":
    main()
