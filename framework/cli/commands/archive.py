"""``linkbench archive``: seals the raw runs of one publication into a card's archive.

    linkbench archive begin STAGING --device gpu --command "reports/gpu/publish.sh OUT"
    ... the parts run, each appending a line to STAGING/parts.tsv ...
    linkbench archive pack STAGING --out OUT        # OUT/<date>-<card>.tar.gz

``begin`` refuses a tree with uncommitted changes (``--allow-dirty`` publishes it, marked
dirty); ``pack`` refuses one whose commit changed while the parts ran.
"""

from __future__ import annotations

from pathlib import Path

import typer

from framework.core.atomic import check_outputs
from framework.core.errors import ConfigError
from framework.harness.results import archive as sealing

archive_app = typer.Typer(no_args_is_help=True, help="Seal a publication's raw runs into one "
                                                     "archive (reports/gpu/publish.sh).")


@archive_app.command("begin")
def begin(staging: Path = typer.Argument(..., help="The publication's staging directory."),
          device: str = typer.Option("gpu", help="gpu or cpu: what the parts run on."),
          command: str = typer.Option("", help="The publication's command, as recorded."),
          allow_dirty: bool = typer.Option(False, "--allow-dirty",
                                           help="Publish a tree with uncommitted changes, "
                                                "marked dirty.")) -> None:
    """Records the commit, the tree's state and the card before any part runs."""
    if device not in ("gpu", "cpu"):
        raise ConfigError("command line", "--device", device, "gpu or cpu")
    record = sealing.begin(staging, device, command, allow_dirty)
    typer.echo(f"archive: {record['card']['name']}, commit {record['commit']} "
               f"({record['tree']}), started {record['started']}")


@archive_app.command("pack")
def pack(staging: Path = typer.Argument(..., help="The staging directory of begin."),
         out: Path = typer.Option(..., help="Directory of the archive <date>-<card>.tar.gz."),
         keep: bool = typer.Option(False, "--keep", help="Keep the staging directory.")
         ) -> None:
    """Writes archive.json and the compressed archive; prints its path and every part's
    status."""
    manifest = sealing.seal(staging)
    target = out / f"{sealing.archive_stem(manifest)}.tar.gz"
    out.mkdir(parents=True, exist_ok=True)
    check_outputs({"--out": target})
    sealing.pack(staging, target)
    for part in manifest["parts"]:
        typer.echo(f"  {part['status']:8s} {part['kind']:8s} {part['name']} (exit {part['exit']})")
    if not keep:
        sealing.clear(staging)
    typer.echo(f"wrote {target}")


def register(app: typer.Typer) -> None:
    """Adds ``archive`` to the ``linkbench`` app."""
    app.add_typer(archive_app, name="archive")
