"""Benchmark: FlockingEnv throughput against VMAS 1.5.2's own ``flocking`` scenario (issue 5).

Run by ``make bench`` (``.venv/bin/python tests/bench/bench_flocking.py``; ``--quick`` for a smoke
run, ``--threads N`` to change the torch thread count, default 1). For 10 robots / 10 obstacles and
30 robots / 50 obstacles at 1, 64, 1024 and 4096 environments it prints agent-steps per second
(n_envs x n_agents x steps / seconds, random actions, CPU) of

* ours: ``FlockingEnv(reward="simple")`` — dynamics with 5 substeps and contacts, LIDAR seeing
  robots *and* obstacles, rewards and observations, autoreset;
* VMAS: ``vmas.make_env("flocking", n_agents, n_obstacles, n_lidar_rays=12)`` — the stock scenario
  (5 substeps, a scripted target agent, LIDAR seeing obstacles only, its own rewards), the one the
  report modified. Our work per step is therefore at least VMAS's.

and the ratio, the physics substeps each uses, and memory per environment: the peak resident set
of a fresh process running that point, less the same process's resident set after imports
(for ours also after loading the compiled kernels, on a one-env step: some 70 MB of Numba's
code, once per process, as VMAS's import is once per process), over
n_envs (includes allocator slack; meaningful at 1024+ environments).

Rates are agent-steps per second of the stepping thread's CPU time (``time.thread_time``; with
one torch thread ours and VMAS both compute in the main thread), so that other processes on a
shared machine count less; the wall-clock rate is kept beside it in the JSON (``wall_rate``).

"Ours" is FlockingEnv as it comes: on CPU its hot loops run as Numba kernels (flocking/kernels.py,
``World.compiled``; the kernels compile once per process, in the warm-up step, or load from
Numba's on-disk cache). Numba's and torch's threads are both one here.

Issue 12 adds, in the same run: the kernels against the fused torch step they replace and the
fused step against the plain one (``World.compiled``, ``World.fused``), the simple scheme against the Gibbs scheme at 8192 environments (time per step
and peak resident set), where each step's time goes (world, LIDAR, distances, rewards,
observation; thread CPU time, so other processes on the machine count less), and the issue's
table in its own form, written to ``runs/bench/flocking_issue12.json`` (``bench_zz_issue12.py``
prints it with the pgm rows). ``--repeat R`` (default 2) keeps each point's best of R runs, for
ours and VMAS alike.

``--gpu`` is issue 12's CUDA run for a machine with a GPU (not part of ``make bench``): 10 robots /
10 obstacles at 1024 to 65,536 environments, ours (the torch code; the kernels are CPU-only) and
VMAS both on CUDA, wall-clock rates, written to ``runs/bench/flocking_gpu.json``.

Each point runs in its own subprocess (clean memory figures; no allocator state carried over),
timed for a few dozen steps or about ``BUDGET_S`` seconds, whichever comes first, after a warm-up
step. Throughput on this shared 2-core machine varies by ±20 % between runs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

SIZES = [(10, 10), (30, 50)]
N_ENVS = [1, 64, 1024, 4096]
MAX_STEPS = 40
BUDGET_S = 6.0
# ours: FlockingEnv(reward="simple") as it comes (on CPU: the Numba kernels, World.compiled);
# ours-torch: the same on the torch code (World.compiled = False: the fused world step);
# ours-plain: the torch code with the plain world step (World.fused = False too);
# gibbs: FlockingEnv(reward="gibbs"), discrete actions, as it comes.
OURS = ("ours", "ours-torch", "ours-plain", "gibbs")
GIBBS_ENVS = 8192  # issue 12's simple-vs-Gibbs point (10 robots, 10 obstacles)
ISSUE_12_JSON = "runs/bench/flocking_issue12.json"
GPU_JSON = "runs/bench/flocking_gpu.json"
GPU_ENVS = [1024, 4096, 16384, 65536]  # issue 12's CUDA run (--gpu): 10 robots, 10 obstacles
DEVICE = "cpu"  # --device: where ours and VMAS run (a CUDA run is timed by the wall clock)


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * (resource.getpagesize() // 1024)


def _sync() -> None:
    """Wait for the GPU's queued work (nothing on CPU), so that wall time counts all of it."""
    if DEVICE != "cpu":
        import torch

        torch.cuda.synchronize()


def _time_steps(step, budget: float) -> tuple[float, float, int]:
    """(wall seconds, this thread's CPU seconds, steps) after a warm-up step."""
    step()  # warm-up
    _sync()
    t0, c0 = time.perf_counter(), time.thread_time()
    n = 0
    while n < MAX_STEPS and (n < 2 or time.perf_counter() - t0 < budget):
        step()
        n += 1
    _sync()
    return time.perf_counter() - t0, time.thread_time() - c0, n


def child(
    impl: str,
    n_agents: int,
    n_obstacles: int,
    n_envs: int,
    threads: int,
    budget: float,
    parts: bool = False,
):
    import torch

    torch.set_num_threads(threads)
    if impl == "vmas":
        import vmas  # noqa: F401  (import cost outside the memory baseline)
    else:
        import flocking

        # the compiled kernels loaded too (Numba's code and compiler state, some 70 MB once per
        # process), like VMAS's import: outside the memory baseline, which is the envs' own
        tiny = flocking.FlockingEnv(
            flocking.FlockingConfig(n_agents=2, n_obstacles=1),
            1,
            reward="gibbs" if impl == "gibbs" else "simple",
            seed=0,
        )
        tiny.reset()
        tiny.step(torch.zeros(1, 2, dtype=torch.long) if tiny.discrete else torch.zeros(1, 2, 2))
        del tiny
    base = _rss_kb()
    dev = torch.device(DEVICE)
    g = torch.Generator(device=dev).manual_seed(0)
    if impl in OURS:
        from flocking import FlockingConfig, FlockingEnv

        cfg = FlockingConfig(n_agents=n_agents, n_obstacles=n_obstacles)
        scheme = "gibbs" if impl == "gibbs" else "simple"
        env = FlockingEnv(cfg, n_envs=n_envs, reward=scheme, seed=0, device=dev)
        env.world.compiled = env.world.compiled and impl not in ("ours-torch", "ours-plain")
        env.world.fused = impl != "ours-plain"
        env.reset()
        substeps = cfg.substeps

        if scheme == "gibbs":  # discrete actions; the env passes their one-hots on as A_j

            def step():
                env.step(
                    torch.randint(0, env.n_actions, (n_envs, n_agents), generator=g, device=dev)
                )

        else:

            def step():
                env.step(torch.rand(n_envs, n_agents, 2, generator=g, device=dev) * 6 - 3)

    else:
        import warnings

        import vmas

        warnings.filterwarnings("ignore")
        env = vmas.make_env(
            "flocking",
            num_envs=n_envs,
            device=DEVICE,
            continuous_actions=True,
            seed=0,
            n_agents=n_agents,
            n_obstacles=n_obstacles,
            n_lidar_rays=12,
        )
        env.reset()
        substeps = env.world._substeps
        u = [float(a.u_range) for a in env.agents]

        def step():
            env.step([(torch.rand(n_envs, 2, generator=g, device=dev) * 2 - 1) * r for r in u])

    wall, cpu, n = _time_steps(step, budget)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    out = {
        # CPU time of the stepping thread: on a shared machine it counts only while this process
        # runs (one torch thread: ours and VMAS compute in the main thread); wall time beside it
        "rate": n_envs * n_agents * n / (cpu if DEVICE == "cpu" else wall),
        "wall_rate": n_envs * n_agents * n / wall,
        "ms_per_step": 1e3 * cpu / n,
        "wall_ms_per_step": 1e3 * wall / n,
        "steps": n,
        "substeps": substeps,
        "mem_per_env_kib": max(peak - base, 0) / n_envs,
        "peak_rss_mib": peak / 1024,
        "base_rss_mib": base / 1024,
    }
    if parts and impl in OURS:
        out["parts"] = _parts(env, step, n_envs, n_agents)
        out["memory_floor"] = _memory_floor(env)
    print(json.dumps(out))


def _memory_floor(env) -> dict[str, float]:
    """What one step's observation writes, and how long merely filling that much memory takes.

    The bytes are those of the tensors of one observation; the fill is ``Tensor.fill_`` of a
    buffer of that size that was written once before (so no page faults), best of 5, thread CPU
    time: the least any code can spend writing the observation on this machine.
    """
    import torch

    obs = env._observe(*env._distances())
    tensors = obs.values() if isinstance(obs, dict) else [obs]
    n_bytes = sum(t.numel() * t.element_size() for t in tensors)
    buffer = torch.empty(n_bytes // 4 + 1)
    buffer.fill_(1.0)
    best = float("inf")
    for _ in range(5):
        t0 = time.thread_time()
        buffer.fill_(0.0)
        best = min(best, time.thread_time() - t0)
    return {"observation_mb": n_bytes / 1e6, "fill_ms": 1e3 * best}


def _parts(env, step, n_envs: int, n_agents: int) -> dict[str, float]:
    """Where one step's time goes: ms of thread CPU per part, each part timed on a fixed state.

    ``step`` is timed the same way (fresh random actions); its parts are the world step (one
    fixed random action, from the state reached), the LIDAR, the pairwise distances, the reward
    scheme and the observation at that state. "other" in the printout is the rest of ``step``:
    action checks and look-ups, the info dict, and the world's extra work on the actions drawn.
    """
    import torch

    acc = torch.rand(n_envs, n_agents, 2, generator=torch.Generator().manual_seed(1)) * 6 - 3
    dist, nbrs = env._distances()
    inputs = env._reward_inputs(acc, torch.zeros(n_envs, n_agents, dtype=torch.bool), dist, nbrs)
    w = env.world
    state = (w.positions, w.velocities, w.target_pos, w.target_vel)

    def world():
        w.positions, w.velocities, w.target_pos, w.target_vel = state
        w.step(acc)

    reps = max(2, min(50, 20_000 // n_envs))
    parts = {
        "step": step,
        "world": world,
        "lidar": env._sense,
        "distances": env._distances,
        "rewards": lambda: env.reward_scheme(inputs),
        "observation": lambda: env._observe(dist, nbrs),
    }
    out: dict = {}
    for name, fn in parts.items():
        fn()
        best = float("inf")
        for _ in range(3):
            t0 = time.thread_time()
            for _ in range(reps):
                fn()
            best = min(best, (time.thread_time() - t0) / reps)
        out[name] = 1e3 * best
    world()  # leave the world where it was
    from torch.profiler import profile

    with profile() as prof:  # the operators that take the step's time, top 6 by own CPU time
        for _ in range(reps):
            step()
    ops = sorted(prof.key_averages(), key=lambda k: -k.self_cpu_time_total)[:6]
    total = sum(k.self_cpu_time_total for k in prof.key_averages())
    out["ops"] = [
        (k.key, round(100 * k.self_cpu_time_total / total, 1), k.count / reps) for k in ops
    ]
    out["ops_per_step"] = sum(k.count for k in prof.key_averages()) / reps
    return out


def compare_child(n_agents: int, n_obstacles: int, n_envs: int, threads: int) -> None:
    """What issue 12's step changes bought, timed interleaved in one process.

    Three environments from the same seed take the same random actions in alternation: on the
    Numba kernels (the default on CPU), on the fused torch world step, and on the plain torch
    step; each step is timed in thread CPU time, best of several rounds. (The torch paths stay
    bit-equal; the kernel's float32 state differs by rounding and drifts apart over the steps,
    which changes only which contacts happen.) The LIDAR is timed the same way at the state
    reached: the compiled cast, one torch cast over robots and obstacles, and two torch casts
    and their minimum.
    """
    import torch

    from flocking import FlockingConfig, FlockingEnv
    from flocking.sensors import _cast, _lidar

    torch.set_num_threads(threads)
    cfg = FlockingConfig(n_agents=n_agents, n_obstacles=n_obstacles)
    paths = {"kernel": (True, True), "fused": (False, True), "plain": (False, False)}
    envs = {}
    for name, (compiled, fused) in paths.items():
        envs[name] = FlockingEnv(cfg, n_envs=n_envs, reward="simple", seed=0)
        envs[name].world.compiled = compiled
        envs[name].world.fused = fused
        envs[name].reset()
    g = torch.Generator().manual_seed(0)
    steps = max(4, min(40, 40_000 // n_envs))
    best = dict.fromkeys(paths, float("inf"))
    for _ in range(3):
        acts = [torch.rand(n_envs, n_agents, 2, generator=g) * 6 - 3 for _ in range(steps)]
        spent = dict.fromkeys(paths, 0.0)
        for a in acts:
            for name, env in envs.items():
                t0 = time.thread_time()
                env.step(a)
                spent[name] += time.thread_time() - t0
        best = {k: min(best[k], spent[k] / steps) for k in best}
    w = envs["fused"].world
    dirs = envs["fused"]._ray_directions
    r, R, rng = cfg.agent_radius, cfg.obstacle_radius, cfg.lidar_range

    def compiled():
        _lidar(w.positions, w.obstacles, R, dirs, rng, r, r, True)

    def one():
        _lidar(w.positions, w.obstacles, R, dirs, rng, r, r, False)

    def two():
        obstacles = _cast(w.positions, w.obstacles, R, dirs, rng, r, False, False)
        torch.minimum(obstacles, _cast(w.positions, w.positions, r, dirs, rng, r, True, False))

    lidar = {}
    reps = max(3, min(50, 20_000 // n_envs))
    for name, fn in (("compiled", compiled), ("one", one), ("two", two)) * 2:
        fn()
        t0 = time.thread_time()
        for _ in range(reps):
            fn()
        lidar[name] = min(lidar.get(name, float("inf")), (time.thread_time() - t0) / reps)
    print(
        json.dumps(
            {
                "kernel_ms": 1e3 * best["kernel"],
                "fused_ms": 1e3 * best["fused"],
                "plain_ms": 1e3 * best["plain"],
                "lidar_compiled_ms": 1e3 * lidar["compiled"],
                "lidar_one_ms": 1e3 * lidar["one"],
                "lidar_two_ms": 1e3 * lidar["two"],
            }
        )
    )


def run_compare(n_agents: int, n_obstacles: int, n_envs: int, threads: int) -> dict:
    cmd = [sys.executable, __file__, "--compare", str(n_agents), str(n_obstacles), str(n_envs)]
    cmd += ["--threads", str(threads)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise RuntimeError(f"compare {n_agents}/{n_obstacles}/{n_envs}:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_point(
    impl: str,
    n_agents: int,
    n_obstacles: int,
    n_envs: int,
    threads: int,
    budget,
    repeat: int = 1,
    parts: bool = False,
):
    """One point in fresh subprocesses; the best of ``repeat`` runs (highest rate)."""
    cmd = [sys.executable, __file__, "--child", impl, str(n_agents), str(n_obstacles)]
    cmd += [str(n_envs), "--threads", str(threads), "--budget", str(budget), "--device", DEVICE]
    if parts:
        cmd.append("--parts")
    best = None
    for _ in range(max(1, repeat)):
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(
                f"{impl} {n_agents}/{n_obstacles}/{n_envs} failed:\n{res.stderr[-2000:]}"
            )
        got = json.loads(res.stdout.strip().splitlines()[-1])
        if best is None or got["rate"] > best["rate"]:
            best = got
    return best


def _rate(x: float) -> str:
    return f"{x / 1e6:.2f} M agent-steps/s" if x >= 1e6 else f"{x / 1e3:.0f} k agent-steps/s"


def issue_12_rows(pts: dict, plain: dict, gibbs: dict | None) -> list[dict]:
    """Issue 12's flocking rows from this run's points, in the issue's order and wording."""
    rows = []
    for (n, o, e), aim, what in (
        ((10, 10, 1024), 50, "FlockingEnv simple, 10 robots / 10 obstacles, 1024 envs"),
        ((10, 10, 4096), 50, "same, 4096 envs"),
        ((10, 10, 64), 30, "same, 64 envs"),
        ((30, 50, 1024), 50, "FlockingEnv, 30 / 50, 1024 envs"),
    ):
        if (n, o, e) not in pts or pts[n, o, e][1] is None:
            continue
        ours, ref = pts[n, o, e]
        ratio = ours["rate"] / ref["rate"]
        row = {
            "measure": what,
            "ours": _rate(ours["rate"]),
            "reference": f"VMAS flocking {_rate(ref['rate'])}",
            "ratio": round(ratio, 1),
            "aim": f"{'keep ' if (n, o) == (30, 50) else ''}>= {aim}x",
            "met": bool(ratio >= aim),
            "ours_rate": ours["rate"],
            "reference_rate": ref["rate"],
            "ours_wall_rate": ours["wall_rate"],
            "reference_wall_rate": ref["wall_rate"],
            "clock": "thread CPU time",
        }
        if (n, o, e) in plain:
            c = plain[n, o, e]
            row["kernel_step_speedup"] = round(c["fused_ms"] / c["kernel_ms"], 2)
            row["fused_step_speedup"] = round(c["plain_ms"] / c["fused_ms"], 2)
            row["compiled_lidar_speedup"] = round(c["lidar_one_ms"] / c["lidar_compiled_ms"], 2)
            row["one_cast_lidar_speedup"] = round(c["lidar_two_ms"] / c["lidar_one_ms"], 2)
        rows.append(row)
    if gibbs is not None:
        s, g = gibbs["simple"], gibbs["gibbs"]
        t_ratio = g["ms_per_step"] / s["ms_per_step"]
        m_ratio = g["peak_rss_mib"] / s["peak_rss_mib"]
        rows.append(
            {
                "measure": f"{gibbs['n_envs']} envs x 10 robots, per step: simple vs Gibbs scheme",
                "ours": (
                    f"{s['ms_per_step']:.0f} ms vs {g['ms_per_step']:.0f} ms; peak RSS "
                    f"{s['peak_rss_mib']:.0f} vs {g['peak_rss_mib']:.0f} MiB"
                ),
                "reference": "-",
                "ratio": round(t_ratio, 2),
                "memory_ratio": round(m_ratio, 2),
                "aim": "Gibbs <= 2x simple, memory <= 1.5x",
                "met": bool(t_ratio <= 2.0 and m_ratio <= 1.5),
                "time_met": bool(t_ratio <= 2.0),
                "memory_met": bool(m_ratio <= 1.5),
                "observation_mb": {
                    k: gibbs[k].get("memory_floor", {}).get("observation_mb")
                    for k in ("simple", "gibbs")
                },
                "observation_fill_ms": {
                    k: gibbs[k].get("memory_floor", {}).get("fill_ms") for k in ("simple", "gibbs")
                },
            }
        )
    return rows


def print_issue_12(rows: list[dict]) -> None:
    print("| measure | ours | reference | ratio now | aim | met? |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ratio = f"{r['ratio']:.1f}x" if r["reference"] != "-" else f"Gibbs {r['ratio']:.2f}x"
        if "memory_ratio" in r:
            ratio += f", memory {r['memory_ratio']:.2f}x"
        met = "yes" if r["met"] else "NO"
        print(f"| {r['measure']} | {r['ours']} | {r['reference']} | {ratio} | {r['aim']} | {met} |")


def print_parts(label: str, point: dict) -> None:
    p = point.get("parts")
    if not p:
        return
    times = {k: v for k, v in p.items() if k not in ("ops", "ops_per_step")}
    rest = times["step"] - sum(v for k, v in times.items() if k != "step")
    cells = "  ".join(f"{k} {v:.2f}" for k, v in times.items() if k != "step")
    print(f"  {label:<28} step {times['step']:.2f} ms = {cells}  other {rest:.2f}")
    ops = ", ".join(
        f"{name.removeprefix('aten::')} {pct:.0f}% ({n:.0f}/step)" for name, pct, n in p["ops"]
    )
    print(f"  {'':<28} {p['ops_per_step']:.0f} aten calls/step (nested included); top: {ops}")


def write_rows(relative: str, rows: list[dict]) -> None:
    """Write ``rows`` as JSON to ``relative`` (a path from the repository's root) and say so."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(root, relative)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(rows, f, indent=1)
    print(f"(written to {relative})")


def gpu_run(have_vmas: bool, threads: int) -> None:
    """Issue 12's CUDA point: FlockingEnv (torch code: the kernels are CPU-only) and VMAS, both
    on the GPU, 10 robots / 10 obstacles, wall-clock rates (CUDA synchronised before reading)."""
    import torch

    if not torch.cuda.is_available():
        print("CUDA is not available here: the --gpu run needs a GPU (skipped)")
        return
    print(f"FlockingEnv vs VMAS flocking on {torch.cuda.get_device_name(0)}, wall clock")
    rows = []
    for n_envs in GPU_ENVS:
        ours = run_point("ours", 10, 10, n_envs, threads, 3.0)
        ref = run_point("vmas", 10, 10, n_envs, threads, 3.0) if have_vmas else None
        ratio = ours["rate"] / ref["rate"] if ref else None
        rows.append({"n_envs": n_envs, "ours": ours, "vmas": ref, "ratio": ratio})
        tail = f" | VMAS {_rate(ref['rate'])} | {ratio:.1f}x" if ref else ""
        print(f"  10/10 {n_envs:>6} envs | ours {_rate(ours['rate'])}{tail}", flush=True)
    write_rows(GPU_JSON, rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--budget", type=float, default=BUDGET_S)
    ap.add_argument("--repeat", type=int, default=2, help="best of R runs per point (default 2)")
    ap.add_argument("--quick", action="store_true", help="1 and 64 envs, short budget")
    ap.add_argument("--child", nargs=4, metavar=("IMPL", "N", "O", "E"))
    ap.add_argument("--parts", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--compare", nargs=3, metavar=("N", "O", "E"), help=argparse.SUPPRESS)
    ap.add_argument("--device", default="cpu", help="cpu (default) or cuda: where both run")
    ap.add_argument(
        "--gpu",
        action="store_true",
        help=f"issue 12's CUDA run: 10/10 at {GPU_ENVS} envs, ours and VMAS on CUDA",
    )
    args = ap.parse_args()
    global DEVICE
    DEVICE = "cuda" if args.gpu else args.device
    if args.child:
        impl, n, o, e = args.child
        child(impl, int(n), int(o), int(e), args.threads, args.budget, args.parts)
        return
    if args.compare:
        n, o, e = args.compare
        compare_child(int(n), int(o), int(e), args.threads)
        return
    try:
        import vmas  # noqa: F401

        have_vmas = True
    except ImportError:
        have_vmas = False
    if args.gpu:
        gpu_run(have_vmas, args.threads)
        return
    envs = [1, 64] if args.quick else N_ENVS
    budget = 1.0 if args.quick else args.budget
    repeat = 1 if args.quick else args.repeat
    print(
        f"FlockingEnv vs VMAS flocking, CPU, torch threads = {args.threads}, random actions, "
        f"best of {repeat} run(s) per point; agent-steps per second of thread CPU time"
    )
    if not have_vmas:
        print("VMAS is not importable (pip install vmas==1.5.2, the 'bench' extra): ours only")
    head = f"{'robots/obst':>11} {'envs':>5} | {'ours agent-steps/s':>18} {'sub':>3} {'KiB/env':>8}"
    if have_vmas:
        head += f" | {'VMAS agent-steps/s':>18} {'sub':>3} {'KiB/env':>8} | {'ratio':>6}"
    print(head)
    t_start = time.perf_counter()
    pts: dict = {}
    profiled = {(10, 10, 64), (10, 10, 1024), (10, 10, 4096), (30, 50, 1024)}
    for n_agents, n_obstacles in SIZES:
        for n_envs in envs:
            key = (n_agents, n_obstacles, n_envs)
            # issue 12's points: best of --repeat; the rest of issue 5's grid once
            reps = repeat if key in profiled else 1
            run = (n_agents, n_obstacles, n_envs, args.threads, budget, reps)
            ours = run_point("ours", *run, parts=key in profiled)
            line = (
                f"{n_agents:>5}/{n_obstacles:<5} {n_envs:>5} | {ours['rate']:>18,.0f} "
                f"{ours['substeps']:>3} {ours['mem_per_env_kib']:>8.1f}"
            )
            ref = None
            if have_vmas:
                ref = run_point("vmas", *run)
                line += (
                    f" | {ref['rate']:>18,.0f} {ref['substeps']:>3} "
                    f"{ref['mem_per_env_kib']:>8.1f} | {ours['rate'] / ref['rate']:>5.1f}x"
                )
            pts[key] = (ours, ref)
            print(line, flush=True)

    print(
        "\nWhat issue 12's changes bought, timed interleaved in one process (ms of thread CPU):"
        "\n  env step on the Numba kernels / the fused torch step / the plain torch step;"
        "\n  LIDAR as the compiled cast / one torch cast / two torch casts and a minimum"
    )
    plain: dict = {}
    for key in sorted(k for k in pts if k[2] > 1 and k in profiled | {(10, 10, 64), (30, 50, 64)}):
        c = plain[key] = run_compare(*key, args.threads)
        print(
            f"  {key[0]:>3}/{key[1]:<3} {key[2]:>5} envs: step {c['kernel_ms']:7.2f} / "
            f"{c['fused_ms']:7.2f} / {c['plain_ms']:7.2f} -> kernels "
            f"{c['fused_ms'] / c['kernel_ms']:.2f}x, fused {c['plain_ms'] / c['fused_ms']:.2f}x"
            f"   LIDAR {c['lidar_compiled_ms']:6.2f} / {c['lidar_one_ms']:6.2f} / "
            f"{c['lidar_two_ms']:6.2f} -> compiled "
            f"{c['lidar_one_ms'] / c['lidar_compiled_ms']:.2f}x, one cast "
            f"{c['lidar_two_ms'] / c['lidar_one_ms']:.2f}x",
            flush=True,
        )

    n_gibbs = 256 if args.quick else GIBBS_ENVS
    print(f"\nSimple vs Gibbs scheme, {n_gibbs} envs x 10 robots / 10 obstacles (issue 12)")
    gibbs: dict = {"n_envs": n_gibbs}
    for _ in range(repeat):  # alternating, so both see the same machine; best of each
        for impl, label in (("ours", "simple"), ("gibbs", "gibbs")):
            got = run_point(impl, 10, 10, n_gibbs, args.threads, budget, 1, parts=True)
            if label not in gibbs or got["rate"] > gibbs[label]["rate"]:
                gibbs[label] = got
    for label in ("simple", "gibbs"):
        g = gibbs[label]
        print(
            f"  {label:<6} {g['ms_per_step']:8.1f} ms/step  peak RSS {g['peak_rss_mib']:6.0f} MiB "
            f"(after imports and kernels {g['base_rss_mib']:.0f} MiB)",
            flush=True,
        )
    print(
        f"  Gibbs / simple: time {gibbs['gibbs']['ms_per_step'] / gibbs['simple']['ms_per_step']:.2f}x"
        f", peak RSS {gibbs['gibbs']['peak_rss_mib'] / gibbs['simple']['peak_rss_mib']:.2f}x"
    )
    for label in ("simple", "gibbs"):
        f = gibbs[label].get("memory_floor")
        if f:
            print(
                f"  {label:<6} observation writes {f['observation_mb']:6.1f} MB a step; filling "
                f"that much memory takes {f['fill_ms']:5.1f} ms here (the floor of the observation)"
            )

    print("\nWhere each step's time goes (ms of thread CPU; each part on a fixed state)")
    for key in sorted(profiled):
        if key in pts:
            print_parts(f"simple {key[0]}/{key[1]}, {key[2]} envs", pts[key][0])
    for label in ("simple", "gibbs"):
        print_parts(f"{label} 10/10, {n_gibbs} envs", gibbs[label])

    print("\nIssue 12, flocking rows (this run):")
    rows = issue_12_rows(pts, plain, None if args.quick else gibbs)
    print_issue_12(rows)
    if not args.quick:
        write_rows(ISSUE_12_JSON, rows)
    print(f"total {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
