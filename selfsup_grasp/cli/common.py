"""What every command family shares, defined once: the command groups, the options that recur
(`--out`, `--seed`, `--workers`, `--backend`, `--quiet`, `--scene`, `--policy`) each with one
validator, and the JSON form of results."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from selfsup_grasp.policies.registry import PolicySpec

Handler = Callable[[argparse.Namespace], int]
POLICY_HELP = ("a policy spec NAME[:TARGET][?OPTION=VALUE&...], e.g. random, heuristic, cnn:runs/cnn0/model.pt, "
               "cnn:runs/cnn0/model.pt?rerank=1&mode=dense")


class Commands:
    """Subcommands, top-level (`collect`) or in a group (`s4g train`, `bench sim`) that any
    family may add to: `commands.group("bench", help).add("sim", handler, help)`."""

    def __init__(self, sub: argparse._SubParsersAction, prefix: str = ""):
        self.sub, self.prefix = sub, prefix
        self.groups: dict[str, Commands] = {}
        self.parsers: dict[str, argparse.ArgumentParser] = {}

    def add(self, name: str, handler: Handler, help: str) -> argparse.ArgumentParser:
        parser = self.sub.add_parser(name, help=help, description=help)
        parser.set_defaults(func=handler)
        self.parsers[name] = parser
        return parser

    def alias(self, old: str, new: "Commands", name: str) -> None:
        """An old spelling (`train`) of a command that moved (`pinto-gupta train`): the same
        options, and a line on stderr saying what replaced it. Call it once `name` is declared."""
        parser = new.parsers[name]
        spelling = f"{new.prefix}{name}"
        old_parser = self.sub.add_parser(old, parents=[parser], add_help=False, help=f"old spelling of `{spelling}`",
                                         description=parser.description)
        old_parser.set_defaults(func=_announced(parser.get_default("func"), f"{self.prefix}{old}", spelling))

    def group(self, name: str, help: str) -> "Commands":
        if name not in self.groups:
            parser = self.sub.add_parser(name, help=help, description=help)
            self.groups[name] = Commands(parser.add_subparsers(dest="what", required=True, metavar="COMMAND"),
                                         f"{self.prefix}{name} ")
        return self.groups[name]


def _announced(handler: Handler, old: str, new: str) -> Handler:
    def run(args: argparse.Namespace) -> int:
        print(f"selfsup-grasp: `{old}` is now `{new}` (the old spelling still works)", file=sys.stderr)
        return handler(args)
    return run


BENCH = "benchmarks that print figures"


def positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def name_and_path(text: str) -> tuple[str, str]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, got {text!r}")
    return name, path


def non_negative(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def add_out(p: argparse.ArgumentParser, default: str | None = None, help: str = "output folder") -> None:
    if default is None:
        p.add_argument("--out", required=True, help=help)
    else:
        p.add_argument("--out", default=default, help=f"{help} (default %(default)s)")


def add_seed(p: argparse.ArgumentParser, default: int | None = 0, help: str = "first seed") -> None:
    p.add_argument("--seed", type=non_negative, default=default,
                   help=help + (" (default %(default)s)" if default is not None else ""))


def add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars or per-epoch lines")


def add_device(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="where nets train and infer: a CUDA device where present (auto, the default), or the CPU")


def add_workers(p: argparse.ArgumentParser, default: int | None = None) -> None:
    p.add_argument("--workers", type=positive, default=default, help="worker processes")


def add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["local", "ray"],
                   help="where scene tasks run: local processes (the default) or Ray")
    p.add_argument("--ray-address", dest="ray_address", help="Ray cluster address (backend ray)")


def add_pool(p: argparse.ArgumentParser, default: int | None = None) -> None:
    """The options of a scene-parallel job: how many workers, and where they run."""
    add_workers(p, default)
    add_backend(p)


def pool_of(args: argparse.Namespace, workers: int):
    """The worker pool the command line asks for (`--backend`, `--ray-address`), `workers` strong."""
    from selfsup_grasp.pipeline.workers import Pool

    return Pool(workers, args.backend or "local", args.ray_address)


def add_scene(p: argparse.ArgumentParser, default: str = "random_train5") -> None:
    p.add_argument("--scene", default=default, help="scene TOML, or a name in envs/ (default %(default)s)")


def add_policies(p: argparse.ArgumentParser, many: bool = True) -> None:
    if many:
        p.add_argument("--policy", action="append", required=True, help=POLICY_HELP + " (repeatable)")
    else:
        p.add_argument("--policy", required=True, help=POLICY_HELP)


def overrides(args: argparse.Namespace, *names: str) -> dict[str, Any]:
    """The options among `names` given on the command line, to replace a config's fields."""
    return {k: getattr(args, k) for k in names if getattr(args, k, None) is not None}


def jsonable(value: Any) -> Any:
    """Results (rates, dataclasses, arrays) as plain JSON values."""
    from selfsup_grasp.evaluation.stats import Rate

    if isinstance(value, Rate):
        return {"k": value.k, "n": value.n, "rate": value.value, "interval": list(value.interval)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.astype(int).tolist() if value.dtype == bool else value.tolist()
    return value


def check_policy(spec: str) -> PolicySpec:
    """A policy spec read whole, once (`parse_spec`), the file it loads there and, where it is a
    model file, its header read: a bad spec or file is one named error before any scene is
    simulated. The command carries the result to its workers."""
    from selfsup_grasp.learning import model_files
    from selfsup_grasp.policies.registry import parse_spec

    parsed = parse_spec(spec).check_target()
    if parsed.target is not None and parsed.target_kind == "model file":
        model_files.header(parsed.target)
    return parsed


def add_portable(p: argparse.ArgumentParser) -> None:
    p.add_argument("--portable", action="store_true",
                   help="train on the one kernel path every x86 processor takes: the same weights on another machine, "
                        "at ~1.3x the time")
