"""The ``mavswarm`` command line: one entry point, one sub-command per job.

Sub-commands are looked up lazily so that ``mavswarm --help`` stays fast and a heavy import
(torch) happens only for the jobs that need it. A job that is not built yet says so and exits
with status 2; it never pretends to work.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

# name -> ("module:function", one-line help). The function takes the remaining argv and returns
# an exit status.
COMMANDS: dict[str, tuple[str, str]] = {
    "assign": ("mavswarm.assign.cli:assign_main", "predict PoI visiting orders for instances"),
    "train": ("mavswarm.assign.cli:train_main", "train a task-assignment policy with REINFORCE"),
    "plan": ("mavswarm.planning.cli:plan_main", "run the path planners on a scenario"),
    "mission": ("mavswarm.mission_cli:mission_main", "mission files: upload, download, show, plan"),
    "fly": ("mavswarm.onboard.fly:fly_main", "fly a scenario's swarm with onboard loops"),
    "demo": ("mavswarm.onboard.demo:demo_main", "fly the demo swarm on the SITL stub"),
}


def _load(target: str) -> Callable[[Sequence[str]], int] | None:
    module_name, func_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module_name.startswith(exc.name):
            return None
        raise
    func = getattr(module, func_name, None)
    return func if callable(func) else None


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="mavswarm", description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=sorted(COMMANDS), help="the job to run")
    if not args or args[0] in ("-h", "--help"):
        parser.print_help()
        for name, (_, text) in sorted(COMMANDS.items()):
            print(f"  {name:8s} {text}")
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r}")
    func = _load(COMMANDS[name][0])
    if func is None:
        print(f"mavswarm {name}: not built yet", file=sys.stderr)
        return 2
    return func(rest)


if __name__ == "__main__":
    raise SystemExit(main())
