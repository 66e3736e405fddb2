"""A card's archive: every raw run a published page is made from, with one manifest.

``reports/gpu/publish.sh`` fills a staging directory and ``linkbench archive`` seals it:

    STAGING/begin.json      what ``begin`` recorded before anything ran (commit, tree, card)
    STAGING/parts.tsv       one line a part: name, kind, exit status, start, end, command
    STAGING/runs/NAME/      run directories of ``linkbench run`` (manifest.json, points/, tables)
    STAGING/frames/NAME/    results of ``linkbench animate --results``
    STAGING/figure7/        figure7.png and figure7.md of ``linkbench figure7``
    STAGING/profile/NAME.json   ``linkbench profile --out``
    STAGING/logs/NAME.txt   each part's output

``pack`` adds ``archive.json`` (ARCHIVE_DOCUMENT) and writes one ``.tar.gz`` of it all, its
members sorted and stamped with the start time, so the same staging packs to the same bytes.
A part that failed or ran past its time limit is in the manifest with that status, never
left out.
"""

from __future__ import annotations

import datetime as dt
import gzip
import io
import json
import re
import shutil
import subprocess
import tarfile
from pathlib import Path
from typing import Any

from framework.core.errors import ConfigError, ResultsError
from framework.core.safe_read import load_json, read_text
from framework.core.switches import switches_set
from framework.harness.measure.environment import SOURCES, _git, _own_repository, _cpu_model
from framework.harness.measure.environment import environment
from framework.harness.results.directory import write_atomic
from framework.harness.results.schema import INT, TEXT, ListOf, MappingOf, Nullable, check

ARCHIVE_VERSION = 1
MANIFEST_NAME = "archive.json"
#: The commands that resumed a publication (publish.sh --resume), one a line.
RESUMED_NAME = "resumed.txt"
KINDS = {"run": "runs", "frames": "frames", "figure7": "figure7", "profile": "profile"}
STATUSES = ("ok", "failed", "timeout")
TIMEOUT_EXITS = (124, 137)  # timeout(1)'s own exit, and a kill after its grace time
_CARD = MappingOf(required=("name", "kind"), known={
    "name": TEXT, "kind": TEXT, "driver": Nullable(TEXT), "memory": Nullable(TEXT),
    "clocks": Nullable(MappingOf(TEXT))})
PART = MappingOf(required=("name", "kind", "path", "status", "exit"), known={
    "name": TEXT, "kind": TEXT, "path": TEXT, "status": TEXT, "exit": INT,
    "started": Nullable(TEXT), "ended": Nullable(TEXT), "command": Nullable(TEXT)})
ARCHIVE_DOCUMENT = MappingOf(
    required=("archive_version", "card", "commit", "tree", "started", "ended", "parts"),
    known={"archive_version": INT, "card": _CARD, "device": Nullable(TEXT), "commit": TEXT,
           "tree": TEXT, "command": Nullable(TEXT), "started": TEXT, "ended": TEXT,
           "host": Nullable(TEXT), "versions": Nullable(MappingOf(Nullable(TEXT))),
           "switches": Nullable(MappingOf(TEXT)), "parts": ListOf(PART)})
_NVIDIA_FIELDS = ("name", "driver_version", "memory.total", "clocks.max.sm", "clocks.max.mem",
                  "clocks.sm", "clocks.mem")


def now() -> str:
    """The UTC time, to the second, as an ISO 8601 text."""
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def tree_state(root: Path = SOURCES) -> tuple[str, bool]:
    """This repository's commit (``git rev-parse HEAD``) and whether its tree is clean
    (``git status --porcelain`` empty, untracked files included).

    Raises:
        ConfigError: ``root`` is not a git checkout of this project (a copy of the sources
            inside another repository, or no git): its commit cannot be recorded.
    """
    head = _git(root, "rev-parse", "HEAD") if _own_repository(root) else None
    if head is None:
        raise ConfigError("archive", "commit", str(root),
                          "a git checkout of linkbench (its top level holding this "
                          "pyproject.toml), whose commit an archive records")
    return head, _git(root, "status", "--porcelain") == ""


def card_info(device: str) -> dict[str, Any]:
    """The card of a ``gpu`` publication (nvidia-smi: name, driver, memory, maximum and
    current clocks), or the CPU's model and cores for ``cpu``."""
    if device != "cpu":
        try:
            out = subprocess.run(["nvidia-smi", f"--query-gpu={','.join(_NVIDIA_FIELDS)}",
                                  "--format=csv,noheader"], capture_output=True, text=True,
                                 timeout=20, check=False)
        except (OSError, subprocess.SubprocessError):
            out = None
        if out is not None and out.returncode == 0 and out.stdout.strip():
            values = [v.strip() for v in out.stdout.splitlines()[0].split(",")]
            fields = dict(zip(_NVIDIA_FIELDS, values))
            clocks = {k: v for k, v in fields.items() if k.startswith("clocks.")}
            return {"name": fields["name"], "kind": "gpu", "driver": fields.get("driver_version"),
                    "memory": fields.get("memory.total"), "clocks": clocks}
    env = environment(backends=[])
    return {"name": f"{_cpu_model()}, {env['cpu_count']} cores", "kind": "cpu",
            "driver": None, "memory": None, "clocks": None}


def card_slug(name: str) -> str:
    """A card's name as one safe path component (``NVIDIA H100 80GB HBM3`` ->
    ``nvidia-h100-80gb-hbm3``), at most 48 characters."""
    slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
    return slug[:48].rstrip("-") or "card"


def begin(staging: Path, device: str, command: str, allow_dirty: bool) -> dict[str, Any]:
    """Records, before anything runs, what the archive states about its tree and card, in
    ``staging/begin.json``.

    Raises:
        ConfigError: the tree has uncommitted changes (or is no checkout) and ``allow_dirty``
            is False.
    """
    try:
        commit, clean = tree_state()
    except ConfigError:
        if not allow_dirty:
            raise
        commit, clean = "unknown", False
    if not clean and not allow_dirty:
        raise ConfigError("archive", "tree", f"{commit} with uncommitted changes",
                          "a clean tree (git status --porcelain empty); commit first, or "
                          "pass --allow-dirty to publish it marked dirty")
    env = environment(backends=[])
    record = {"card": card_info(device), "device": device, "commit": commit,
              "tree": "clean" if clean else "dirty", "command": command, "started": now(),
              "host": env["host"], "versions": {"python": env["python"], **env["packages"]},
              "switches": switches_set()}
    staging.mkdir(parents=True, exist_ok=True)
    write_atomic(staging / "begin.json", json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record


def read_parts(staging: Path) -> list[dict[str, Any]]:
    """The parts of ``staging/parts.tsv``, each with its status (ok, failed or timeout) and
    its path inside the archive.

    Raises:
        ResultsError: a malformed line, an unknown kind or a repeated name.
    """
    path, parts = staging / "parts.tsv", []
    text = read_text(path, "parts list", staging) if path.exists() else ""
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split("\t")
        if len(fields) != 6 or fields[1] not in KINDS or not fields[2].lstrip("-").isdigit():
            raise ResultsError(f"{path}: line {number}: {line[:80]!r}, expected name, kind "
                               f"({', '.join(KINDS)}), exit, start, end, command by tabs")
        name, kind, code, started, ended, command = fields
        code = int(code)
        status = "ok" if code == 0 else "timeout" if code in TIMEOUT_EXITS else "failed"
        where = KINDS[kind] if kind == "figure7" else f"{KINDS[kind]}/{name}"
        where += ".json" if kind == "profile" else ""
        parts.append({"name": name, "kind": kind, "path": where, "status": status, "exit": code,
                      "started": started, "ended": ended, "command": command})
    names = [p["name"] for p in parts]
    if len(set(names)) != len(names):
        raise ResultsError(f"{path}: a part name appears twice ({sorted(names)})")
    return parts


def seal(staging: Path) -> dict[str, Any]:
    """Writes ``staging/archive.json`` from ``begin.json`` and ``parts.tsv``, after checking
    that the tree is the one that ran (the same commit, still clean where it was).

    Raises:
        ConfigError: the commit or the tree changed while the parts ran.
        ResultsError: ``begin.json`` or ``parts.tsv`` is missing or malformed.
    """
    record = load_json(staging / "begin.json", "archive start record", staging)
    if record.get("commit") != "unknown":
        commit, clean = tree_state()
        if commit != record["commit"] or (record["tree"] == "clean" and not clean):
            raise ConfigError("archive", "tree", f"{commit} (clean: {clean})",
                              f"{record['commit']} ({record['tree']}), the tree the parts ran "
                              "on; run the publication again")
    manifest = {"archive_version": ARCHIVE_VERSION, **record, "ended": now(),
                "parts": read_parts(staging)}
    check(staging / MANIFEST_NAME, "archive", manifest, ARCHIVE_DOCUMENT)
    write_atomic(staging / MANIFEST_NAME, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest


def archive_stem(manifest: dict[str, Any]) -> str:
    """``<date>-<card>``: the name of an archive and of its page."""
    return f"{manifest['started'][:10]}-{card_slug(manifest['card']['name'])}"


def pack(staging: Path, out: Path) -> Path:
    """``staging`` (sealed) as one ``.tar.gz`` at ``out``: regular files and directories only,
    sorted, owned by nobody, stamped with the archive's start time; logs of at most 1 MiB.

    Raises:
        ResultsError: ``staging`` holds a symlink or another kind of file.
    """
    manifest = load_json(staging / MANIFEST_NAME, "archive manifest", staging)
    stamp = dt.datetime.fromisoformat(manifest["started"]).timestamp()
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for path in sorted(staging.rglob("*")):
            name = path.relative_to(staging).as_posix()
            if path.is_symlink() or not (path.is_file() or path.is_dir()):
                raise ResultsError(f"{path}: not a regular file or directory; an archive "
                                   "holds neither links nor devices")
            if path.name == ".lock":
                continue
            info = tarfile.TarInfo(name)
            info.mtime, info.uid, info.gid, info.uname, info.gname = int(stamp), 0, 0, "", ""
            if path.is_dir():
                info.type, info.mode = tarfile.DIRTYPE, 0o755
                tar.addfile(info)
                continue
            data = path.read_bytes()
            data = data[-2 ** 20:] if name.startswith("logs/") else data
            info.size, info.mode = len(data), 0o644
            tar.addfile(info, io.BytesIO(data))
    write_atomic(out, gzip.compress(buffer.getvalue(), 9, mtime=int(stamp)))
    return out


def clear(staging: Path) -> None:
    """Removes a staging directory once its archive is written."""
    shutil.rmtree(staging)


__all__ = ["ARCHIVE_DOCUMENT", "ARCHIVE_VERSION", "MANIFEST_NAME", "archive_stem", "begin",
           "card_info", "card_slug", "pack", "read_parts", "seal", "tree_state"]
