"""``lda`` on dense instances: messages per actuator against the coupling, and the head's share.

Instances: the first step of ``preset("paper", roi=60, r_x=8, n_a=N, n_p=N, n_s=3N)`` (one
connected subsystem of N actuators; infeasible rows relaxed) for N = 40, 100, 200, 500 (or
the ``--sizes`` given). For each: the coupling graph (b_j'b_k != 0, computed here from B),
the multi-actuator delay rows and how many actuators they hold, the ledger's inner messages
per actuator per inner round against each actuator's number of coupled neighbours, outer and
total messages per actuator per step, the iterations, and the median time of a cold solve
(after one untimed solve: compile, layout, set-up; sizes from 500 on are timed once).

The head's share of the step is measured: the solves run with ``Settings.time_head`` on,
which makes the compiled kernel read ``time.perf_counter`` (through ``numba.objmode``)
around every dual step of every head and add the time to ``kernel.HEAD_CLOCK``; the share is
that sum over the step's time, in the same solve (the switch costs two exits from compiled
code per dual step, ~µs). Run ``python -m comparisons.bench.lda_dense``; Markdown goes to
stdout.

``--head-solver all`` (the default) adds the heads' dual Newton solvers side by side
(``dense``: LU factorisation; ``cg``: matrix-free conjugate gradients; ``reduced``: the
QP's systems on the unbound rows only, see ``docs/lda.md``): per N the coupling (non-zeros
of B'B), each solver's step time and head time, outer iterations and CG fallbacks, and the
log-log slopes of step time and coupling against N over the sizes (``cg`` only up to
``--cg-max``: it is the slowest by far).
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
from wsancvx.solvers.lda import kernel


def dense_instance(n: int, seed: int = 0) -> PrimalProblem:
    """The first step of the dense family at N = n actuators (rows relaxed if infeasible)."""
    config = preset("paper", roi=60, r_x=8, n_a=n, n_p=n, n_s=3 * n)
    problem, _ = relax_infeasible_rows(first_step_problem(build_scenario(config, seed)))
    return problem


#: Sizes from this one on are timed once (a dense step there takes seconds).
ONE_REPEAT_FROM = 500


def _timed(solver: str, **options: object) -> Method:
    """``lda`` with the head's solver and the kernel's head timer switched on."""
    method = make_method("lda", head_solver=solver, **options)
    method.settings = method.settings._replace(time_head=1)  # type: ignore[attr-defined]
    return method


def _median_time(method: Method, problem: PrimalProblem, repeats: int
                 ) -> tuple[float, float, SolveResult]:
    """Median step time and median head time (``kernel.HEAD_CLOCK``) of cold solves."""
    result = method.solve(problem)  # untimed: compile or cache load, layout, set-up
    times, heads = [], []
    for _ in range(repeats if problem.n_a < ONE_REPEAT_FROM else 1):
        kernel.HEAD_CLOCK[:] = 0.0
        start = time.perf_counter()
        result = method.solve(problem)
        times.append(time.perf_counter() - start)
        heads.append(float(kernel.HEAD_CLOCK[0]))
    return statistics.median(times), statistics.median(heads), result


def multi_rows(problem: PrimalProblem) -> tuple[int, int]:
    """The multi-actuator delay rows and the actuators in at least one of them."""
    indptr, cols, _, _ = problem.delay_csr
    multi = np.flatnonzero(np.diff(indptr) >= 2)
    members = np.unique(np.concatenate([cols[indptr[r]:indptr[r + 1]] for r in multi])
                        if len(multi) else np.zeros(0, dtype=int))
    return len(multi), len(members)


def row(n: int, repeats: int) -> str:
    """One table row for N = n (the default head solver)."""
    problem = dense_instance(n)
    gram = (problem.B.T @ problem.B).toarray()
    degree = ((gram != 0) & ~np.eye(problem.n_a, dtype=bool)).sum(axis=1)
    method = make_method("lda")
    t_full, head, result = _median_time(_timed(method.options["head_solver"]), problem,
                                        repeats)
    ledger = result.extras["ledger"]
    rounds = ledger["subsystems"]["inner"][0]
    by_phase = ledger["per_actuator_by_phase"]
    per_round = np.asarray(by_phase["inner"]["sent_messages"]) / rounds
    outer = np.mean(by_phase["outer"]["sent_messages"])
    rows, members = multi_rows(problem)
    assert np.all(per_round <= degree) and result.iterations is not None
    return (f"| {n} | {ledger['subsystems']['size'][0]} | {rows} / {members} "
            f"| {degree.mean():.1f} / {degree.max()} "
            f"| {per_round.mean():.1f} / {per_round.max():.0f} | {n - 1} | {outer:.1f} "
            f"| {ledger['messages'] / n:.0f} | {result.status.value} "
            f"| {result.iterations['outer']} / {rounds} | {t_full * 1e3:.1f} "
            f"| {head * 1e3:.1f} ({head / t_full:.0%}) |")


def _slope(sizes: list[int], values: list[float]) -> float:
    """The least-squares slope of log(values) against log(sizes)."""
    return float(np.polyfit(np.log(sizes), np.log(values), 1)[0])


SOLVERS = ("dense", "cg", "reduced")


def _same(a: SolveResult, b: SolveResult) -> bool:
    """Same status, objective to 1e-9 relative and outputs to 1e-6."""
    assert a.objective is not None and b.objective is not None
    return (a.status is b.status and abs(a.objective - b.objective) <= 1e-9 * abs(a.objective)
            and float(np.max(np.abs(np.asarray(a.u) - np.asarray(b.u)))) <= 1e-6)


def head_table(sizes: list[int], repeats: int, cg_max: int) -> str:
    """The heads' solvers side by side: step and head time, outer iterations, fallbacks,
    slopes."""
    lines = ["| N | coupling nnz(B'B) | " + " | ".join(f"{s} step ms (head ms)" for s in SOLVERS)
             + " | reduced / dense | outer " + " / ".join(SOLVERS) + " | cg fallbacks "
             "| same optimum as dense |",
             "| " + " | ".join(["---"] * (len(SOLVERS) + 6)) + " |"]
    coupling: list[float] = []
    times: dict[str, list[float]] = {s: [] for s in SOLVERS}
    for n in sizes:
        problem = dense_instance(n)
        nnz = (problem.B.T @ problem.B).nnz
        coupling.append(float(nnz))
        result, cells = {}, []
        for solver in SOLVERS:
            if solver == "cg" and n > cg_max:
                cells.append("—")
                continue
            t, head, result[solver] = _median_time(_timed(solver), problem, repeats)
            times[solver].append(t)
            cells.append(f"{t * 1e3:.1f} ({head * 1e3:.1f})")
        outer = [str(result[s].iterations["outer"]) if s in result else "—"  # type: ignore[index]
                 for s in SOLVERS]
        same = all(_same(result["dense"], result[s]) for s in result)
        fallbacks = result["cg"].extras["head_fallbacks"] if "cg" in result else "—"
        lines.append(f"| {n} | {nnz} | " + " | ".join(cells)
                     + f" | {times['reduced'][-1] / times['dense'][-1]:.2f} "
                     f"| {' / '.join(outer)} | {fallbacks} | {'yes' if same else 'NO'} |")
    if len(sizes) > 1:
        slopes = ", ".join(
            f"{s} step {_slope(sizes[:len(times[s])], times[s]):.2f}"
            + (f" ({sizes[0]} … {sizes[len(times[s]) - 1]})" if len(times[s]) < len(sizes)
               else "")
            for s in SOLVERS if len(times[s]) > 1)
        lines.append(f"\nlog-log slope against N ({sizes[0]} … {sizes[-1]}): coupling "
                     f"{_slope(sizes, coupling):.2f}, {slopes}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    """Print the table and publish it (``results/bench_lda_dense.md``, stamped)."""
    from comparisons.report import publish_markdown

    parser = argparse.ArgumentParser(description=plain(__doc__))
    parser.add_argument("--sizes", type=int, nargs="+", default=[40, 100, 200, 500])
    parser.add_argument("--repeats", type=int, default=5, help="timed solves per size")
    parser.add_argument("--quick", action="store_true", help="sizes 40 and 100, 2 repeats")
    parser.add_argument("--head-solver", choices=["default", "all"], default="all",
                        help="all (default): also the heads' solvers side by side")
    parser.add_argument("--cg-max", type=int, default=200,
                        help="largest N at which the cg head solver is run")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats = [n for n in args.sizes if n <= 100], 2
    lines = ["| N | subsystem | multi-actuator rows / their actuators "
             "| neighbours mean / max | inner msgs per actuator per round "
             "mean / max | peers (N − 1) | outer msgs per actuator | msgs per actuator per "
             "step | status | outer / inner rounds | step ms | head ms (share, measured) |",
             "| " + " | ".join(["---"] * 12) + " |"]
    lines += [row(n, args.repeats) for n in args.sizes]
    table = "\n".join(lines)
    text = ("# LDA on dense subsystems: neighbour-only messages and the head's share\n\n"
            f"{'quick' if args.quick else 'full'} run, {args.repeats} timed solves per size, "
            "warm-up excluded.\n\n" + table)
    facts = {"table": table}
    if args.head_solver == "all":
        heads = head_table(args.sizes, args.repeats, args.cg_max)
        text += "\n\n## The heads' dual Newton solvers: dense, cg, reduced\n\n" + heads
        facts["heads"] = heads
    return publish_markdown(text, "comparisons.bench.lda_dense", args.quick, facts, None,
                            argv)


if __name__ == "__main__":
    main()
