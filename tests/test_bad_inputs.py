"""Every file a user hands over is checked by name: one line naming the file, the field and what
was expected, exit code 2, and nothing written (model files: tests/test_model_files.py)."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest

TRUNCATED_STORE = b"SQLite format 3\x00" + b"\x00" * 20  # a store cut off in its first page


def _files(folder: Path) -> None:
    (folder / "empty.toml").write_text("")
    (folder / "plan.toml").write_text('name = "mine"\n')
    (folder / "typed.toml").write_text('name = 3\npolicies = []\ntables = []\n')
    (folder / "ablation.toml").write_text("table = 3\n")
    (folder / "unknown.toml").write_text('name = "x"\ncolour = "red"\n')
    for name, db in (("truncated", "trials.sqlite"), ("empty_store", "trials.sqlite"), ("labels", "labels.sqlite")):
        (folder / name).mkdir()
        (folder / name / db).write_bytes(TRUNCATED_STORE if name == "truncated" else b"")
    from selfsup_grasp.data.trial_store import TrialStore

    TrialStore.create(folder / "future" / "trials.sqlite", {"name": "from a later selfsup-grasp"}).close()
    db = sqlite3.connect(folder / "future" / "trials.sqlite")
    with db:
        db.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    db.close()


OUT = ["--out", "{o}"]
CASES = {  # what is wrong: (the command, the line it must print)
    "a comparison file without its keys":
        (["compare", "{d}/empty.toml", *OUT], "empty.toml: no key 'name' (also missing: policies, tables)"),
    "a reproduction plan without its keys":
        (["reproduce", "{d}/plan.toml", "--dry-run", *OUT], "plan.toml: no key 'summary'"),
    "a field of the wrong type": (["compare", "{d}/typed.toml", *OUT], "typed.toml.name: expected str, got 3"),
    "a table file's field of the wrong type":
        (["ablate", "{d}/ablation.toml", *OUT], "ablation.toml.table: expected str, got 3"),
    "an unknown key": (["compare", "{d}/unknown.toml", *OUT], "unknown.toml: unknown key 'colour'"),
    "a truncated trial store": (["stats", "{d}/truncated"], "truncated/trials.sqlite: not a readable trial store"),
    "an empty trial store": (["stats", "{d}/empty_store"], "empty_store/trials.sqlite: not a readable trial store"),
    "a folder holding another kind of store": (["stats", "{d}/labels"], "labels/trials.sqlite: no trial store here"),
    "a store of another schema version": (["stats", "{d}/future"], "future/trials.sqlite: schema version 99, this "
                                                                   "selfsup-grasp reads versions 1 to"),
    "S4G training on a trial store":
        (["s4g", "train", "--labels", "{d}/truncated", *OUT], "truncated/labels.sqlite: no S4G label store here"),
    "planar training on a damaged store":
        (["pinto-gupta", "train", "--data", "{d}/truncated", *OUT], "truncated/trials.sqlite: not a readable trial"),
}


def _listing(folder: Path) -> list[Path]:
    """What a folder holds, but SQLite's own sidecars of a store a reader opened (-shm, -wal)."""
    return sorted(p.relative_to(folder) for p in folder.rglob("*") if not p.name.endswith(("-shm", "-wal")))


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_input_is_one_named_line_exit_2_and_writes_nothing(tmp_path, cli, case):
    given = tmp_path / "given"
    given.mkdir()
    _files(given)
    before = _listing(given)
    args, message = CASES[case]
    out = tmp_path / "out"
    result = cli(*[a.format(d=given, o=out) for a in args])
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr, result.stderr
    assert not out.exists(), f"{case}: wrote {out}"
    assert _listing(given) == before
    shutil.rmtree(given)
