"""``lda`` on dense instances: messages per actuator against the coupling, and the head's share.

Instances: the first step of ``preset("paper", roi=60, r_x=8, n_a=N, n_p=N, n_s=3N)`` (one
connected subsystem of N actuators; infeasible rows relaxed) for N = 40, 100, 200 (or the
``--sizes`` given). For each: the coupling graph (b_j'b_k != 0, computed here from B), the
ledger's inner messages per actuator per inner round against each actuator's number of
coupled neighbours, outer and total messages per actuator per step, the iterations, and the
median time of a cold solve (after one untimed solve: compile, layout, set-up).

The head's share of the step is estimated by subtraction: a run capped at one outer
iteration (``max_outer=1``: the first inner layer and the members' evaluation, no dual step)
prices an inner round (with every fixed cost of a solve in it, so the price is too high);
the head's dual steps take at least what the full step costs beyond its inner rounds at
that price (a lower bound, 0 where the fixed costs dominate). Run
``python -m comparisons.bench.lda_dense``; Markdown goes to stdout.

``--head-solver both`` (the default) adds the heads' dual Newton solvers side by side
(``dense``: LU factorisation; ``cg``: matrix-free conjugate gradients, see ``docs/lda.md``):
per N the coupling (non-zeros of B'B), each solver's step time, outer iterations and CG fallbacks,
and the log-log slopes of step time and coupling against N over the sizes.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from wsancvx.cli.common import plain
from wsancvx.problem import PrimalProblem
from wsancvx.problem.construction import first_step_problem, relax_infeasible_rows
from wsancvx.problem.result import SolveResult
from wsancvx.scenario import build_scenario, preset
from wsancvx.solvers import make_method
from wsancvx.solvers.base import Method


def dense_instance(n: int, seed: int = 0) -> PrimalProblem:
    """The first step of the dense family at N = n actuators (rows relaxed if infeasible)."""
    config = preset("paper", roi=60, r_x=8, n_a=n, n_p=n, n_s=3 * n)
    problem, _ = relax_infeasible_rows(first_step_problem(build_scenario(config, seed)))
    return problem


def _median_time(method: Method, problem: PrimalProblem, repeats: int
                 ) -> tuple[float, SolveResult]:
    result = method.solve(problem)  # untimed: compile or cache load, layout, set-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = method.solve(problem)
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def row(n: int, repeats: int) -> str:
    """One table row for N = n."""
    problem = dense_instance(n)
    gram = (problem.B.T @ problem.B).toarray()
    degree = ((gram != 0) & ~np.eye(problem.n_a, dtype=bool)).sum(axis=1)
    t_full, result = _median_time(make_method("lda"), problem, repeats)
    t_one, first = _median_time(make_method("lda", max_outer=1), problem, repeats)
    ledger = result.extras["ledger"]
    rounds = ledger["subsystems"]["inner"][0]
    by_phase = ledger["per_actuator_by_phase"]
    per_round = np.asarray(by_phase["inner"]["sent_messages"]) / rounds
    outer = np.mean(by_phase["outer"]["sent_messages"])
    round_cost = t_one / first.extras["ledger"]["subsystems"]["inner"][0]
    head = max(0.0, t_full - rounds * round_cost)
    assert np.all(per_round <= degree) and result.iterations is not None
    return (f"| {n} | {ledger['subsystems']['size'][0]} | {degree.mean():.1f} / {degree.max()} "
            f"| {per_round.mean():.1f} / {per_round.max():.0f} | {n - 1} | {outer:.1f} "
            f"| {ledger['messages'] / n:.0f} | {result.status.value} "
            f"| {result.iterations['outer']} / {rounds} | {t_full * 1e3:.1f} "
            f"| {round_cost * 1e6:.1f} | ≥ {head * 1e3:.1f} (≥ {head / t_full:.0%}) |")


def _slope(sizes: list[int], values: list[float]) -> float:
    """The least-squares slope of log(values) against log(sizes)."""
    return float(np.polyfit(np.log(sizes), np.log(values), 1)[0])


def head_table(sizes: list[int], repeats: int) -> str:
    """The heads' solvers side by side: step time, outer iterations, fallbacks, slopes."""
    lines = ["| N | coupling nnz(B'B) | dense step ms | cg step ms | cg / dense "
             "| outer dense / cg | cg fallbacks | same optimum |",
             "| " + " | ".join(["---"] * 8) + " |"]
    coupling: list[float] = []
    times: dict[str, list[float]] = {"dense": [], "cg": []}
    for n in sizes:
        problem = dense_instance(n)
        nnz = (problem.B.T @ problem.B).nnz
        coupling.append(float(nnz))
        result = {}
        for solver in ("dense", "cg"):
            t, result[solver] = _median_time(make_method("lda", head_solver=solver), problem,
                                             repeats)
            times[solver].append(t)
        a, b = result["dense"], result["cg"]
        assert a.iterations is not None and b.iterations is not None
        assert a.objective is not None and b.objective is not None
        same = (a.status is b.status and abs(a.objective - b.objective)
                <= 1e-9 * abs(a.objective)
                and float(np.max(np.abs(np.asarray(a.u) - np.asarray(b.u)))) <= 1e-6)
        lines.append(f"| {n} | {nnz} | {times['dense'][-1] * 1e3:.1f} "
                     f"| {times['cg'][-1] * 1e3:.1f} "
                     f"| {times['cg'][-1] / times['dense'][-1]:.2f} "
                     f"| {a.iterations['outer']} / {b.iterations['outer']} "
                     f"| {b.extras['head_fallbacks']} | {'yes' if same else 'NO'} |")
    if len(sizes) > 1:
        lines.append(f"\nlog-log slope against N ({sizes[0]} … {sizes[-1]}): coupling "
                     f"{_slope(sizes, coupling):.2f}, dense step "
                     f"{_slope(sizes, times['dense']):.2f}, cg step "
                     f"{_slope(sizes, times['cg']):.2f}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    """Print the table and publish it (``results/bench_lda_dense.md``, stamped)."""
    from comparisons.report import publish_markdown

    parser = argparse.ArgumentParser(description=plain(__doc__))
    parser.add_argument("--sizes", type=int, nargs="+", default=[40, 100, 200])
    parser.add_argument("--repeats", type=int, default=5, help="timed solves per size")
    parser.add_argument("--quick", action="store_true", help="sizes 40 and 100, 2 repeats")
    parser.add_argument("--head-solver", choices=["dense", "both"], default="both",
                        help="both (default): also the heads' dense and cg solvers side by side")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats = [n for n in args.sizes if n <= 100], 2
    lines = ["| N | subsystem | neighbours mean / max | inner msgs per actuator per round "
             "mean / max | peers (N − 1) | outer msgs per actuator | msgs per actuator per "
             "step | status | n_λ / n_u | step ms | inner round µs (upper bound) "
             "| head ms (share) |",
             "| " + " | ".join(["---"] * 12) + " |"]
    lines += [row(n, args.repeats) for n in args.sizes]
    table = "\n".join(lines)
    text = ("# LDA on dense subsystems: neighbour-only messages and the head's share\n\n"
            f"{'quick' if args.quick else 'full'} run, {args.repeats} timed solves per size, "
            "warm-up excluded.\n\n" + table)
    facts = {"table": table}
    if args.head_solver == "both":
        heads = head_table(args.sizes, args.repeats)
        text += "\n\n## The heads' dual Newton solvers: dense (LU) and cg\n\n" + heads
        facts["heads"] = heads
    return publish_markdown(text, "comparisons.bench.lda_dense", args.quick, facts, None,
                            argv)


if __name__ == "__main__":
    main()
