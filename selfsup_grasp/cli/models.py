"""Model files: `selfsup-grasp convert-model OLD NEW --trust`, the one command that unpickles."""

from __future__ import annotations

import argparse

from selfsup_grasp.cli.common import Commands


def cmd_convert_model(args: argparse.Namespace) -> int:
    from selfsup_grasp.learning.model_files import convert_legacy

    print(convert_legacy(args.old, args.new, trust=args.trust))
    return 0


def add_commands(commands: Commands) -> None:
    p = commands.add("convert-model", cmd_convert_model,
                     "rewrite a model file of the old pickle format (model.pt, checkpoint.pt, hog_models.joblib) as "
                     "one that holds only data; this opens the pickle with unpicklers that build data and nothing else "
                     "(a crafted file is refused): only with --trust")
    p.add_argument("old", help="the pickled model file")
    p.add_argument("new", help="the data-only file to write (a new path)")
    p.add_argument("--trust", action="store_true", help="I trust where OLD came from: unpickle it")
