"""``castsim scenarios``: the shipped scenarios (package data ``castsim.scenarios``).

    castsim scenarios [list] [--json]          each name with its one-line description
    castsim scenarios show NAME                print the scenario's TOML (every key commented), then
                                               its unmeasured inputs with their plausible ranges
    castsim scenarios copy NAME FILE [-f]      write an editable copy (or -o FILE) (refuses an existing FILE)
    castsim scenarios schema                   print the JSON Schema of a scenario file (for editors)

They are read with ``importlib.resources``, so this works from an installed wheel as
well as from a checkout. Exit 0 done, 2 an unknown name or a refused output file.
"""
from __future__ import annotations

import argparse
import json
import sys
from importlib import resources

from castsim.outputs import OutputRefused, check_output
from castsim.services.argtypes import add_output, outputs
from castsim.services.scenario import DEFAULT_SCENARIO, ScenarioError, loads_scenario, shipped_scenarios

__all__ = ["add_parser", "scenario_text", "descriptions"]


def scenario_text(name: str) -> str:
    """The shipped scenario ``name``'s TOML; ScenarioError (exit 2) for an unknown name."""
    names = shipped_scenarios()
    if name not in names:
        raise ScenarioError(name, "(name)", f"no shipped scenario of that name (shipped: {', '.join(names)})")
    return (resources.files("castsim.scenarios") / f"{name}.toml").read_text(encoding="utf-8")


def descriptions() -> dict[str, str]:
    """name -> its validated one-line ``run.description`` (every shipped scenario)."""
    return {n: loads_scenario(scenario_text(n), f"{n}.toml").description for n in shipped_scenarios()}


def _list(args: argparse.Namespace) -> int:
    desc = descriptions()
    if args.json:
        print(json.dumps([{"name": n, "description": d, "default": n == DEFAULT_SCENARIO}
                          for n, d in desc.items()]))
        return 0
    width = max(map(len, desc))
    for n, d in desc.items():
        print(f"{n:<{width}}  {d}")
    print(f"\n(`castsim run NAME` runs one, `castsim scenarios show NAME` prints it, "
          f"`castsim scenarios copy NAME FILE` makes an editable copy)")
    return 0


def unmeasured_block(name: str, text: str) -> str:
    """TOML comment lines: each unmeasured input of scenario ``name`` (its TOML ``text``) with
    its value, plausible range and source (`castsim.services.designer.uncertainty`), so
    `show`'s output stays a valid TOML."""
    from castsim.services.designer.uncertainty import RANGES, range_line
    scenario = loads_scenario(text, f"{name}.toml")
    lines = ["", "# unmeasured inputs: key = value unit (what; plausible lo–hi, sampling scale; source)",
             "# (castsim.services.designer.uncertainty.RANGES; docs/README-solvers.md, \"Unmeasured inputs\")"]
    return "\n".join([*lines, *(f"#   {range_line(k, scenario)}" for k in RANGES)]) + "\n"


def _show(args: argparse.Namespace) -> int:
    text = scenario_text(args.name)
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
    sys.stdout.write(unmeasured_block(args.name, text))
    return 0


def _copy(args: argparse.Namespace) -> int:
    text = scenario_text(args.name)
    outputs(args)
    out = check_output(args.out, force=args.force, flag="FILE")
    out.write_text(text, encoding="utf-8")
    print(f"castsim scenarios: wrote {out} (a copy of {args.name}; run it with `castsim run {out}`)",
          file=sys.stderr)
    return 0


def _schema(args: argparse.Namespace) -> int:
    from castsim.services.scenario_model import schema
    print(json.dumps(schema(), indent=2, ensure_ascii=False))
    return 0


def _main(args: argparse.Namespace) -> int:
    try:
        return (args.action or _list)(args)
    except (ScenarioError, OutputRefused) as exc:
        print(f"castsim scenarios: error: {exc}", file=sys.stderr)
        return 2


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``castsim scenarios`` (sets ``func(args) -> exit code``)."""
    names = ", ".join(shipped_scenarios())
    text = f"list, show or copy the shipped scenarios ({names}), or print their JSON Schema"
    p = subparsers.add_parser("scenarios", help=text,
                              description="List the shipped scenarios with their one-line descriptions "
                                          "(the default action), print one (show NAME), write an "
                                          "editable copy (copy NAME FILE) or print the files' JSON Schema "
                                          "(schema).",
                              epilog=f"Shipped: {names}. Exit code: 0 done, 2 unknown name or refused FILE.")
    p.add_argument("--json", action="store_true", help="list: one JSON array of {name, description, default}")
    p.set_defaults(func=_main, action=None)
    sub = p.add_subparsers(dest="scenarios_command", metavar="ACTION")
    ls = sub.add_parser("list", help="each shipped scenario with its one-line description (the default)")
    ls.add_argument("--json", action="store_true", help="one JSON array of {name, description, default}")
    ls.set_defaults(action=_list)
    show = sub.add_parser("show", help="print a shipped scenario's TOML, then its unmeasured inputs' "
                                       "plausible ranges and sources (as comments)",
                          description="Print a shipped scenario's TOML, then, as TOML comments, each unmeasured "
                                      "input (line and leader EI and damping, drag, air density, the fly, "
                                      "the rod's damping and braking): its value, plausible range, sampling "
                                      "scale and source; a shipped value chosen for numerics outside the "
                                      "range is marked a regulariser (docs/README-solvers.md, \"Unmeasured "
                                      "inputs\").")
    show.add_argument("name", metavar="NAME", help=f"a shipped scenario ({names})")
    show.set_defaults(action=_show)
    copy = sub.add_parser("copy", help="write an editable copy of a shipped scenario")
    copy.add_argument("name", metavar="NAME", help=f"a shipped scenario ({names})")
    add_output(copy, "FILE", "the file to write, as -o FILE or after NAME (refused if it exists, unless --force)",
               positional_help="the file to write (or -o FILE)")
    copy.add_argument("-f", "--force", action="store_true", help="overwrite an existing FILE")
    copy.set_defaults(action=_copy)
    sch = sub.add_parser("schema", help="print the JSON Schema of a scenario file (for editors; the same as "
                                        "the checked-in scenarios/scenario.schema.json)",
                         description="Print the JSON Schema (2020-12) of a scenario TOML file: every table and "
                                     "key with its type, range, default and unit. A TOML editor uses it with "
                                     "a first line `#:schema ./scenario.schema.json` (Taplo, VS Code's Even "
                                     "Better TOML). The checks between keys (a step dividing the window, "
                                     "OD > ID) are `castsim run --check`'s.")
    sch.set_defaults(action=_schema)
    return p
