"""The gap suite's summary tables: per method, per family, on infeasible instances, and the
reference's own success rate. Column definitions: :data:`COLUMNS` (quoted in the report)."""

from __future__ import annotations

from typing import Any

from comparisons.suites import maximum, median, shifted_geometric_mean

#: Shift of the shifted geometric mean of times (s): runs faster than ~10 ms count alike.
TIME_SHIFT_S = 0.01
#: A failed run's time counts as this many times the slowest run on the same instance.
FAILURE_PENALTY = 10.0

#: Every column of the per-method tables, defined (the report prints this list).
COLUMNS: dict[str, str] = {
    "runs": "runs on judged feasible instances of the group",
    "success %": "share of runs whose output is within the method's tolerance of the "
                 "certified reference (relative gap ≤ tol.objective and relative "
                 "violation ≤ tol.violation)",
    "correct %": "share of runs whose own claim agrees with that check (claiming a solution "
                 "↔ success)",
    "success % (1e-6)": "success by the default tolerance, the same for every method",
    "correct % (1e-6)": "correct by the default tolerance",
    "optimal uncertified": "runs with status `optimal` whose own shared certificate "
                           "(`Certificate.is_optimal`, default tolerances) does not prove it",
    "optimal but failed": "runs with status `optimal` that fail the check against the "
                          "reference (dishonest claims)",
    "failed where ref. certified": "runs that returned no solution (`error`, "
                                   "`iteration_limit`, or `infeasible` on a feasible "
                                   "instance) where the reference certified an optimum",
    "median abs. rel. gap": "median of |J(u) − J_ref| / |J_ref| over runs with an output",
    "max abs. rel. gap": "largest |J(u) − J_ref| / |J_ref| (unsigned: a point below the "
                         "reference counts by its distance too)",
    "max violation": "largest relative constraint violation of an output",
    "median outer it., median inner it.": "the method's iterations per run (outer: "
                                          "multiplier updates; inner: primal steps; 0 where "
                                          "the method does not report them)",
    "median setup ms": "median set-up time (model building) as the method reports it",
    "median solve ms": "median solve time as the method reports it (no warm-up in it)",
    "warm-up s": "time spent warming the method up (compiles, first builds) in the processes "
                 "that ran it, counted in the group of each process's first cell of the "
                 "method; never part of the set-up and solve times",
    "SGM time ms": "shifted geometric mean of set-up + solve time, shift 10 ms, a failed "
                   "run counted at 10 × the slowest run on its instance",
    "SGM time (rel.)": "SGM time divided by the best method of the group (1 = fastest)",
    "SGM solve (rel.)": "the same for solve time alone",
}


#: The columns of the other tables of the section, defined (the report prints them).
OTHER_COLUMNS: dict[str, dict[str, str]] = {
    "reference": {
        "feasible instances": "instances of the family that the closed-form check finds "
                              "feasible",
        "certified, certified %": "of those, how many the reference certified",
        "by METHOD": "certified by that back-end of the reference chain",
        "not certified": "left unjudged: no back-end certified them",
    },
    "families": {"loop, dense, widely-scaled": "one column per family: success % of the "
                                               "method's runs on its judged feasible "
                                               "instances, runs in brackets"},
    "infeasible": {
        "reported infeasible %": "runs that answered `infeasible` (the success of a run on "
                                 "an infeasible instance)",
        "correct %": "runs whose claim agrees with that",
        "median time ms": "median set-up + solve time",
    },
    "failures": {
        "verdict": "our judgement of the run against the reference (solved, failed)",
        "rel_gap": "(J(u) − J_ref) / |J_ref|, signed: below 0 the output is under the optimum, "
                   "which only an infeasible point can reach",
        "max_violation": "largest relative constraint violation",
        "message": "the method's stopping reason and the certificate's verdict",
    },
}


def _penalised_times(frame: Any, column: str) -> Any:
    """Times with failures replaced by FAILURE_PENALTY × the slowest run of the instance."""
    slowest = frame.groupby("instance")[column].transform("max")
    failed = frame["success"] != True  # noqa: E712 (object column with None)
    return frame[column].where(~failed, FAILURE_PENALTY * slowest)


def _honesty(runs: Any) -> dict[str, int]:
    optimal = runs["status"] == "optimal"
    no_solution = runs["claim"] != "solved"
    return {
        "optimal uncertified": int((optimal & ~runs["certified"].astype(bool)).sum()),
        "optimal but failed": int((optimal & (runs["verdict"] == "failed")).sum()),
        "failed where ref. certified": int(no_solution.sum()),
    }


def summarize(frame: Any) -> Any:
    """Per group of judged feasible instances and method: rates, honesty counts, gaps,
    iterations, times, SGMs (columns defined in :data:`COLUMNS`).

    Infeasible instances are summarised apart (:func:`summarize_infeasible`): the closed-form
    pre-check answers them in microseconds, and their times would otherwise flatter every
    method's means alike.
    """
    import pandas as pd

    judged = frame[(frame["verdict"] != "unjudged") & frame["feasible"]].copy()
    records = []
    for group, part in judged.groupby("group", sort=True):
        part = part.copy()
        part["pen_total"] = _penalised_times(part, "total_time_s")
        part["pen_solve"] = _penalised_times(part, "solve_time_s")
        sgm_total = {m: shifted_geometric_mean(p["pen_total"], TIME_SHIFT_S)
                     for m, p in part.groupby("method")}
        sgm_solve = {m: shifted_geometric_mean(p["pen_solve"], TIME_SHIFT_S)
                     for m, p in part.groupby("method")}
        best_total, best_solve = min(sgm_total.values()), min(sgm_solve.values())
        for method, runs in part.groupby("method", sort=False):
            records.append({
                "group": group, "method": method, "runs": len(runs),
                "success %": 100.0 * runs["success"].astype(bool).mean(),
                "correct %": 100.0 * runs["correct"].astype(bool).mean(),
                "success % (1e-6)": 100.0 * runs["success_uniform"].astype(bool).mean(),
                "correct % (1e-6)": 100.0 * runs["correct_uniform"].astype(bool).mean(),
                **_honesty(runs),
                "median abs. rel. gap": median(runs["rel_gap"].abs()),
                "max abs. rel. gap": maximum(runs["rel_gap"].abs()),
                "max violation": maximum(runs["max_violation"]),
                "median outer it.": median(runs["iterations_outer"]),
                "median inner it.": median(runs["iterations_inner"]),
                "median messages": median(runs["messages"]),
                "median setup ms": 1e3 * median(runs["setup_time_s"]),
                "median solve ms": 1e3 * median(runs["solve_time_s"]),
                "warm-up s": float(runs["warmup_time_s"].fillna(0.0).sum()),
                "SGM time ms": 1e3 * sgm_total[method],
                "SGM time (rel.)": sgm_total[method] / best_total,
                "SGM solve (rel.)": sgm_solve[method] / best_solve,
            })
    return pd.DataFrame.from_records(records)


def summarize_families(frame: Any) -> Any:
    """Success % of every method on the judged feasible instances of each family (runs in
    brackets), one row per method."""
    import pandas as pd

    judged = frame[(frame["verdict"] != "unjudged") & frame["feasible"]]
    families = [f for f in ("loop", "dense", "widely-scaled") if f in set(judged["family"])]
    families += sorted(set(judged["family"]) - set(families))
    records = []
    for method, runs in judged.groupby("method", sort=False):
        record: dict[str, Any] = {"method": method}
        for family in families:
            part = runs[runs["family"] == family]
            record[family] = (f"{100.0 * part['success'].astype(bool).mean():.0f} % "
                              f"({len(part)})" if len(part) else "-")
        records.append(record)
    return pd.DataFrame.from_records(records)


def summarize_infeasible(frame: Any) -> Any:
    """Per method on infeasible instances: how often infeasibility was reported."""
    import pandas as pd

    part = frame[~frame["feasible"]]
    return pd.DataFrame.from_records([
        {"method": method, "runs": len(runs),
         "reported infeasible %": 100.0 * runs["success"].astype(bool).mean(),
         "correct %": 100.0 * runs["correct"].astype(bool).mean(),
         "median time ms": 1e3 * median(runs["total_time_s"])}
        for method, runs in part.groupby("method", sort=False)
    ])


def summarize_reference(frame: Any) -> Any:
    """The reference's own success rate per family: feasible instances, how many certified,
    and by which back-end (after how many tries)."""
    import pandas as pd

    from comparisons.suites.gap.reference import REFERENCE_METHODS

    instances = frame[frame["feasible"]].drop_duplicates("instance")
    records = []
    for family, part in instances.groupby("family", sort=False):
        certified = part["reference_method"].astype(bool)
        record: dict[str, Any] = {
            "family": family, "feasible instances": len(part),
            "certified": int(certified.sum()),
            "certified %": 100.0 * float(certified.mean()),
        }
        for name in REFERENCE_METHODS:
            record[f"by {name}"] = int((part["reference_method"] == name).sum())
        record["not certified"] = int((~certified).sum())
        records.append(record)
    return pd.DataFrame.from_records(records)
