"""Per-step time of ``lda`` in this checkout against another checkout, interleaved step by step.

Run ``python -m comparisons.bench.lda_engines --baseline PATH`` with PATH a second checkout
(e.g. ``git worktree add ../base <commit>``). Two worker processes, one per checkout, build
the same instances and solve every workload once untimed (the Numba compile or cache load,
layouts, every first-use cost stay out of the times). Then, block after block, both solve
the same workloads step by step in lockstep: step k of a workload is solved by one checkout
and then by the other (which one goes first alternates), each timing its own
``Method.solve()`` on a fresh copy of the instance. Each pair of times is taken under the
same machine load, so the table reports the median of the paired ratios (this / baseline)
beside the median times.

Workloads: warm-started closed loops (instances PP(1..K) of the noise-free sequence driven by
``clarabel``, infeasible rows relaxed; steps k >= 2 timed) at n_a = 30 and 300 on lossless
links, the n_a = 30 loop at loss 0.3, cold first steps (seeds 0-4) at loss 0.3, and cold
first steps (seeds 0-1) of a dense instance, one connected subsystem of 200 actuators
(``preset("paper", roi=60, r_x=8, n_a=200, n_p=200, n_s=600)``, rows relaxed). The
workers use only what both checkouts have in common (``make_method("lda", ...)`` and the
instance builders). Markdown goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from wsancvx.cli.common import plain

#: The worker, run in each checkout with that checkout first on sys.path. Commands, one per
#: line: "begin NAME" (a new method for a workload), "step NAME K" (solve its step K, warm
#: from the previous step if the workload is warm), "quit"; one JSON line answers each.
WORKER = r'''
import json, sys, time
from wsancvx.problem import DelayRows
from wsancvx.problem.construction import first_step_problem, relax_infeasible_rows
from wsancvx.scenario import build_scenario, preset
from wsancvx.simulation.noise_free import problem_sequence
from wsancvx.solvers import make_method

steps, seed = int(sys.argv[1]), int(sys.argv[2])

def fresh(problem):
    d = problem.delay
    rows = None if d is None else DelayRows(coef=d.coef, T_th=d.T_th, T_d=d.T_d, poi=d.poi)
    return problem.replace(delay=rows)

def loop(name, k):
    scenario = build_scenario(preset(name), seed)
    return [relax_infeasible_rows(p)[0] for p in problem_sequence(scenario, k, "clarabel")]

workloads = {
    "loop n_a=30, lossless": (loop("paper", steps), {}, True),
    "loop n_a=300, lossless": (loop("scaled-300", max(4, steps // 4)), {}, True),
    "loop n_a=30, loss 0.3": (loop("paper", steps), {"loss": 0.3, "seed": 11}, True),
    "dense first steps N=200": (
        [relax_infeasible_rows(first_step_problem(build_scenario(preset(
            "paper", roi=60, r_x=8, n_a=200, n_p=200, n_s=600), s)))[0] for s in range(2)],
        {}, False),
    "first steps n_a=30, loss 0.3": (
        [first_step_problem(build_scenario(preset("paper"), s)) for s in range(5)],
        {"loss": 0.3, "seed": 11}, False),
}
state = {}

def begin(name):
    state[name] = [make_method("lda", **workloads[name][1]), None]

def step(name, k):
    problems, _, warm = workloads[name]
    method, previous = state[name]
    copy = fresh(problems[k])
    start = time.perf_counter()
    result = method.solve(copy, warm_start=previous if warm else None)
    elapsed = time.perf_counter() - start
    state[name][1] = result
    return {"time": elapsed, "result": [result.status.value, result.objective,
                                        result.iterations, result.messages]}

for name in workloads:  # untimed: compile or load the kernel, layouts, first-use costs
    begin(name)
    for k in range(len(workloads[name][0])):
        step(name, k)
print(json.dumps({name: [len(w[0]), w[2]] for name, w in workloads.items()}), flush=True)
for line in sys.stdin:
    words = line.split(" ", 1)
    if words[0] == "begin":
        begin(words[1].strip())
        print("{}", flush=True)
    elif words[0] == "step":
        name, k = words[1].rsplit(" ", 1)
        print(json.dumps(step(name, int(k))), flush=True)
    else:
        break
'''


class Worker:
    """One checkout's worker process."""

    def __init__(self, root: Path, steps: int, seed: int) -> None:
        env = {**os.environ, "PYTHONPATH": str(root)}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER, str(steps), str(seed)], cwd=root, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        #: workload -> [number of steps, warm-started]
        self.workloads: dict[str, list[Any]] = self._read()

    def _read(self) -> Any:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker exited with {self.proc.wait()}")
        return json.loads(line)

    def ask(self, command: str) -> Any:
        """Send one command, return its answer."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        self.proc.wait()


def _agreement(a: list[Any], b: list[Any]) -> str:
    """How the two checkouts' results compare on one workload (status, J, iterations)."""
    same_status = all(x[0] == y[0] for x, y in zip(a, b, strict=True))
    rel = max(abs(x[1] - y[1]) / abs(y[1]) for x, y in zip(a, b, strict=True))
    same_iter = sum(x[2] == y[2] for x, y in zip(a, b, strict=True))
    return (f"{'same' if same_status else 'DIFFERENT'} statuses, max |ΔJ|/|J| {rel:.1e}, "
            f"iterations equal on {same_iter}/{len(a)}")


def main(argv: list[str] | None = None) -> str:
    """Run the interleaved comparison and print the Markdown table."""
    parser = argparse.ArgumentParser(description=plain(__doc__))
    parser.add_argument("--baseline", required=True, type=Path,
                        help="root of the checkout to compare against")
    parser.add_argument("--blocks", type=int, default=10,
                        help="passes over every workload")
    parser.add_argument("--steps", type=int, default=20, help="steps of the n_a = 30 loops")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed of the loops")
    args = parser.parse_args(argv)
    here = Path(__file__).resolve().parents[2]
    workers = {"this": Worker(here, args.steps, args.seed),
               "baseline": Worker(args.baseline.resolve(), args.steps, args.seed)}
    plan = workers["this"].workloads
    times: dict[str, dict[str, list[float]]] = {w: {n: [] for n in plan} for w in workers}
    results: dict[str, dict[str, list[Any]]] = {w: {} for w in workers}
    turn = 0
    for _ in range(args.blocks):
        for name, (n_steps, warm) in plan.items():
            for worker in workers.values():
                worker.ask(f"begin {name}")
            for w in workers:
                results[w][name] = []
            for k in range(n_steps):
                turn += 1
                order = ["this", "baseline"] if turn % 2 else ["baseline", "this"]
                for who in order:
                    answer = workers[who].ask(f"step {name} {k}")
                    results[who][name].append(answer["result"])
                    if k or not warm:  # warm loops: steps k >= 2
                        times[who][name].append(answer["time"])
    for worker in workers.values():
        worker.close()
    lines = [f"# lda per-step time: this checkout against {args.baseline}", "",
             f"{args.blocks} passes; each step solved by both checkouts in turn (order "
             "alternating); medians of the per-step times and of the paired ratios.", "",
             "| workload | timed steps | this (ms) | baseline (ms) | ratio this / baseline "
             "(median of pairs) | results |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in plan:
        mine, base = times["this"][name], times["baseline"][name]
        ratio = statistics.median(m / b for m, b in zip(mine, base, strict=True))
        lines.append(f"| {name} | {len(mine)} | {1e3 * statistics.median(mine):.3f} | "
                     f"{1e3 * statistics.median(base):.3f} | {ratio:.2f} | "
                     f"{_agreement(results['this'][name], results['baseline'][name])} |")
    text = "\n".join(lines) + "\n"
    print(text)
    return text


if __name__ == "__main__":
    main()
