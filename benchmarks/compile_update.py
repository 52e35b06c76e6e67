"""``torch.compile`` of a whole off-policy gradient step, against the eager step in one run.

    TORCHINDUCTOR_CACHE_DIR=~/.cache/casnet_warp/inductor \\
        python benchmarks/compile_update.py --cases crawler-expert study-crawler-casnet

For each case (``benchmarks/update_cost.py``'s cases) two learners are built from the same
seed; one runs ``algo._update`` (replay sample, critic loss, backward, optimiser step, actor
loss, backward, optimiser step, polyak) eagerly, the other the same method through
``torch.compile`` (inductor, CPU). Printed per case:

- what dynamo makes of the step (``torch._dynamo.explain`` on a third copy): graphs, graph
  breaks and their first reasons;
- the compile time: the first compiled call's wall time (printed beside one eager step's),
  then the next eager + compiled pair (recompiles show there);
- ms per step, eager and compiled, timed in alternating repeats (medians), with the CPU ms
  of the timing thread;
- how far the two learners' parameters are apart after the same steps from the same state
  (max abs difference; 0 means bit-identical).

Run it twice with the same ``TORCHINDUCTOR_CACHE_DIR`` to see what inductor's on-disk caches
(FX graph cache, AOTAutograd cache) save a second process. Torch on one thread.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import update_cost  # noqa: E402


def params(algo) -> dict[str, torch.Tensor]:
    return {f"{n}/{k}": v.detach().clone() for n, m in algo._modules().items()
            for k, v in m.state_dict().items()}


def max_diff(a: dict, b: dict) -> float:
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)


def explain(case: str) -> str:
    import torch._dynamo as dynamo

    algo = update_cost.build(case)
    dynamo.reset()
    ex = dynamo.explain(algo._update)()
    reasons = []
    for br in ex.break_reasons[:4]:
        where = br.user_stack[-1] if br.user_stack else None
        loc = f" at {Path(where.filename).name}:{where.lineno}" if where else ""
        reasons.append(f"{br.reason.splitlines()[0][:110]}{loc}")
    dynamo.reset()
    return (f"{ex.graph_count} graphs, {ex.graph_break_count} graph breaks, "
            f"{ex.op_count} ops in graphs; first breaks: " + " | ".join(reasons))


def run_case(case: str, steps: int, repeats: int, do_explain: bool) -> None:
    import torch._dynamo as dynamo
    from torch._dynamo.utils import counters

    print(f"## {case}", flush=True)
    if do_explain:
        t0 = time.perf_counter()
        print(f"explain: {explain(case)} ({time.perf_counter() - t0:.0f} s)", flush=True)
    eager = update_cost.build(case)
    comp = update_cost.build(case)
    d0 = max_diff(params(eager), params(comp))
    print(f"same start: max |diff| {d0:g}", flush=True)
    t0 = time.perf_counter()
    eager._update()
    t_eager = time.perf_counter() - t0
    dynamo.reset()
    counters.clear()
    step = torch.compile(comp._update)
    t0 = time.perf_counter()
    step()
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    eager._update()
    step()
    t_second = time.perf_counter() - t0
    print(f"compile: first call {t_first:.1f} s (eager step {t_eager * 1e3:.0f} ms), second "
          f"pair {t_second:.1f} s; unique graphs {counters['stats'].get('unique_graphs', 0)}, "
          f"calls captured {counters['stats'].get('calls_captured', 0)}, recompiles so far "
          f"{sum(counters['recompiles'].values()) if counters['recompiles'] else 0}",
          flush=True)
    times: dict[str, list[tuple[float, float]]] = {"eager": [], "compiled": []}
    fns = {"eager": eager._update, "compiled": step}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(steps):
                fn()
            times[k].append(((time.perf_counter() - t0) / steps,
                             (time.thread_time() - c0) / steps))
    ms = {k: statistics.median(w for w, _ in v) * 1e3 for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) * 1e3 for k, v in times.items()}
    n = 2 + repeats * steps
    d = max_diff(params(eager), params(comp))
    print(f"| {case} | eager {ms['eager']:.1f} ms ({cpu['eager']:.1f} CPU) | compiled "
          f"{ms['compiled']:.1f} ms ({cpu['compiled']:.1f} CPU) | eager / compiled "
          f"{ms['eager'] / ms['compiled']:.2f}x | params after {n} steps: max |diff| {d:.3g} | "
          f"unique graphs {counters['stats'].get('unique_graphs', 0)}, graph breaks "
          f"{sum(counters['graph_break'].values())}, recompile reasons "
          f"{len(counters['recompiles'])} |", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["crawler-expert", "study-crawler-casnet"])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-explain", action="store_true")
    ap.add_argument("--recompile-limit", type=int, default=None,
                    help="torch._dynamo.config.recompile_limit (dynamo's default: 8); past it "
                         "a frame runs eagerly")
    args = ap.parse_args()
    if args.recompile_limit is not None:
        import torch._dynamo.config as dynamo_config

        dynamo_config.recompile_limit = args.recompile_limit
    from casnet_warp.sim import quiet_warp

    quiet_warp()
    torch.set_num_threads(1)
    print(f"# compile_update: torch {torch.__version__}, one thread, load average "
          f"{os.getloadavg()[0]:.1f}, TORCHINDUCTOR_CACHE_DIR="
          f"{os.environ.get('TORCHINDUCTOR_CACHE_DIR', '(default)')}", flush=True)
    for case in args.cases:
        run_case(case, args.steps, args.repeats, not args.no_explain)
    print(f"# load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
