"""The ``wsancvx`` command.

Sub-commands: ``demo``, ``solve``, ``export-instance``, ``methods`` (and, as later modules
register them, ``simulate`` and ``compare``). Bad input gives exit status 2 and one line
naming the file and the field; nothing is written and no traceback is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from wsancvx.errors import ProblemError, WsancvxError
from wsancvx.fileio import write_atomic

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2

#: Sub-commands added by other modules: name -> (configure parser, run) .
EXTRA_COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None],
                                Callable[[argparse.Namespace], int]]] = {}


class _Parser(argparse.ArgumentParser):
    """argparse that exits with status 2 and one line (its default), never a traceback."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"wsancvx: error: {message}\n")


def _parse_options(pairs: Sequence[str]) -> dict[str, Any]:
    """``key=value`` pairs; values are read as JSON when they parse, else kept as strings."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise WsancvxError(f"option {pair!r}: expected key=value")
        try:
            options[key] = json.loads(raw)
        except json.JSONDecodeError:
            options[key] = raw
    return options


def _format_table(rows: list[tuple[str, str]]) -> str:
    width = max(len(key) for key, _ in rows)
    return "\n".join(f"  {key.ljust(width)}  {value}" for key, value in rows)


def _fmt(value: float | None, spec: str = ".6g") -> str:
    return "-" if value is None else format(value, spec)


def _result_rows(result: Any) -> list[tuple[str, str]]:
    cert = result.certificate
    rows = [
        ("method", result.method),
        ("status", result.status.value),
        ("objective J", _fmt(result.objective, ".10g")),
        ("max violation", _fmt(result.max_violation, ".2e")),
    ]
    if cert is not None:
        rows += [
            ("stationarity", _fmt(cert.stationarity, ".2e")),
            ("duality-gap bound", _fmt(cert.gap_bound, ".2e")),
            ("certified lower bound", _fmt(cert.lower_bound, ".10g")),
        ]
    if result.iterations:
        rows.append(("iterations", ", ".join(f"{k} {v}" for k, v in result.iterations.items())))
    if result.messages is not None:
        rows.append(("messages", str(result.messages)))
    if result.infeasible_rows:
        rows.append(("infeasible rows (POI)", str(result.infeasible_rows)))
    rows += [
        ("setup time", f"{result.setup_time_s * 1e3:.2f} ms"),
        ("solve time", f"{result.solve_time_s * 1e3:.2f} ms"),
    ]
    return rows


# ------------------------------------------------------------------ commands
def _cmd_methods(args: argparse.Namespace) -> int:
    from wsancvx.solvers import REGISTRY, is_installed

    if args.json:
        print(json.dumps([
            {"name": info.name, "installed": is_installed(info.name),
             "delay_rows": info.handles_delay, "requires": list(info.requires),
             "extra": info.extra, "description": info.description}
            for info in REGISTRY.values()
        ], indent=2))
        return EXIT_OK
    header = f"{'method':<12} {'installed':<9} {'delay rows':<10} {'install with':<22} description"
    print(header)
    print("-" * len(header))
    for info in REGISTRY.values():
        extra = "core" if info.extra == "(core)" else f"wsancvx[{info.extra}]"
        print(f"{info.name:<12} {'yes' if is_installed(info.name) else 'no':<9} "
              f"{'yes' if info.handles_delay else 'no':<10} {extra:<22} {info.description}")
    return EXIT_OK


def _cmd_solve(args: argparse.Namespace) -> int:
    from wsancvx.problem import PrimalProblem
    from wsancvx.solvers import make_method

    path = Path(args.instance)
    if not path.is_file():
        raise WsancvxError(f"{path}: no such file")
    try:
        problem = PrimalProblem.load(path)
    except ProblemError as exc:
        raise WsancvxError(f"{path}: {exc}") from None
    method = make_method(args.method, **_parse_options(args.option))
    result = method.solve(problem)
    if args.json:
        print(json.dumps(result.to_json_dict()))
    else:
        print(f"{path} (n_a = {problem.n_a}, n_p = {problem.n_p}, "
              f"{problem.m_delay} delay rows)")
        print(_format_table(_result_rows(result)))
    return EXIT_OK


def _scenario_from_args(args: argparse.Namespace) -> Any:
    from wsancvx.scenario import build_scenario, preset

    overrides: dict[str, Any] = {}
    for key in ("deployment", "energy_mode", "threshold_rule", "delay_rows"):
        value = getattr(args, key, None)
        if value is not None:
            overrides[key] = value
    return build_scenario(preset(args.preset, **overrides), args.seed)


def _cmd_export(args: argparse.Namespace) -> int:
    from wsancvx.sequence import problem_at_step

    scenario = _scenario_from_args(args)
    problem = problem_at_step(scenario, args.step)
    problem.meta.update({"preset": args.preset, "step": args.step})
    write_atomic(Path(args.output), json.dumps(problem.to_dict()))
    feasibility = problem.feasibility()
    verdict = ("feasible" if feasibility.feasible
               else f"INFEASIBLE rows {feasibility.infeasible_rows}")
    print(f"wrote {args.output}: n_a = {problem.n_a}, n_p = {problem.n_p}, "
          f"{problem.m_delay} delay rows, {verdict}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    from wsancvx.builder import first_step_problem
    from wsancvx.solvers import make_method

    scenario = _scenario_from_args(args)
    coverage = scenario.coverage()
    problem = first_step_problem(scenario)
    result = make_method(args.method).solve(problem)
    J1, J2 = problem.objective_parts(result.u) if result.u is not None else (None, None)
    sizes = [len(s.states) for s in scenario.subsystems]
    print(f"wsancvx demo: preset {args.preset!r}, seed {args.seed}, first control step")
    print(_format_table([
        ("actuators / sensors / POIs", f"{scenario.n_a} / {scenario.n_s} / {scenario.n_p}"),
        ("deployment", scenario.config.deployment),
        ("POIs without sensor", str(len(coverage.pois_without_sensor))),
        ("POIs without actuator", str(len(coverage.pois_without_actuator))),
        ("controllable / observable (PBH)", f"{coverage.controllable} / {coverage.observable}"),
        ("spectral radius of A", f"{coverage.spectral_radius:.3f}"
         + ("" if coverage.open_loop_stable else " (open-loop unstable)")),
        ("independent subsystems κ", f"{len(sizes)} (largest {max(sizes)} states)"),
        ("delay rows", str(problem.m_delay)),
        ("J1 (control error)", _fmt(J1, ".8g")),
        ("J2 (energy)", _fmt(J2, ".8g")),
        *_result_rows(result),
    ]))
    return EXIT_OK


def _add_scenario_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="paper",
                        help="paper | random-events | scaled-N (default: paper)")
    parser.add_argument("--seed", type=int, default=0, help="deployment seed (default 0)")
    parser.add_argument("--deployment", choices=("uniform", "covered"))
    parser.add_argument("--energy-mode", dest="energy_mode", choices=("battery", "per-step"))
    parser.add_argument("--threshold-rule", dest="threshold_rule",
                        choices=("table1", "responsible"))
    parser.add_argument("--delay-rows", dest="delay_rows", choices=("active", "onset", "none"))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = _Parser(prog="wsancvx", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = commands.add_parser("demo", help="solve the first control step of a preset")
    _add_scenario_options(demo)
    demo.add_argument("--method", default="clarabel")
    demo.set_defaults(run=_cmd_demo)

    solve = commands.add_parser("solve", help="solve a wsancvx-pp-v1 instance file")
    solve.add_argument("instance", help="path of the JSON instance")
    solve.add_argument("--method", default="clarabel", help="see `wsancvx methods`")
    solve.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                       help="method option (repeatable), value parsed as JSON")
    solve.add_argument("--json", action="store_true", help="print one JSON object")
    solve.set_defaults(run=_cmd_solve)

    export = commands.add_parser("export-instance", help="write PP(k) of a preset as JSON")
    _add_scenario_options(export)
    export.add_argument("--step", type=int, default=1, help="control step k >= 1 (default 1)")
    export.add_argument("-o", "--output", required=True, help="file to write")
    export.set_defaults(run=_cmd_export)

    methods = commands.add_parser("methods", help="list every method and what it needs")
    methods.add_argument("--json", action="store_true")
    methods.set_defaults(run=_cmd_methods)

    for name, (configure, run) in EXTRA_COMMANDS.items():
        summary = (run.__doc__ or "").strip().splitlines()
        sub = commands.add_parser(name, help=summary[0] if summary else None)
        configure(sub)
        sub.set_defaults(run=run)
    return parser


def _load_extra_commands() -> None:
    """Import the modules that register further sub-commands, if they are present."""
    import importlib

    for module in ("wsancvx.simulation.cli", "comparisons.cli"):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wsancvx`` command."""
    try:
        _load_extra_commands()
        args = build_parser().parse_args(argv)
        if getattr(args, "step", 1) < 1:
            raise WsancvxError("--step must be >= 1")
        return int(args.run(args))
    except WsancvxError as exc:
        print(f"wsancvx: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("wsancvx: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # never a traceback for users
        print(f"wsancvx: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
