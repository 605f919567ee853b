"""Read and write campaigns (``millstab.campaign/1``): a folder, a ``.zip`` of it, or zip bytes.

:func:`read_campaign` reads ``campaign.json`` and every file it names, collects every problem
(:class:`~solver.io.problems.Problem`) and raises one
:class:`~solver.io.problems.CampaignError` listing them all, or returns the complete
:class:`CampaignData`: nothing is half-imported. :func:`write_campaign` writes through a temporary
folder (or file) and a rename, so a reader never sees a partial campaign either.
"""

from __future__ import annotations

import abc

import io
import json
import os
import posixpath
import shutil
import tempfile
import zipfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from pydantic import ValidationError

from .. import model
from .frf import read_frf_csv, read_frf_uff, write_frf_csv, write_frf_uff
from .models import Campaign, consistency_problems, reference_problems
from .problems import CampaignError, FileProblems, Problem, with_lines
from .signals import SIGNAL_FORMATS, Recording, read_signals, write_signals

CAMPAIGN_FILE = "campaign.json"
FRF_FORMATS = {".csv": "csv", ".uff": "uff", ".unv": "uff"}
#: refuse absurd uploads before unpacking them [bytes]
MAX_UNPACKED = 2 * 1024**3


@dataclass(frozen=True)
class CampaignData:
    """A campaign with the content of every file it names.

    Parameters
    ----------
    campaign : Campaign
        The validated ``campaign.json``.
    frfs : dict of str to Frf
        Receptance of each FRF entry, by id (converted to receptance [m/N]).
    recordings : dict of str to Recording
        Signals of each cut that has them, by cut id.
    """

    campaign: Campaign
    frfs: dict[str, model.Frf] = field(default_factory=dict)
    recordings: dict[str, Recording] = field(default_factory=dict)


@dataclass(frozen=True)
class CampaignSummary:
    """What ``millstab campaign check`` prints.

    Parameters
    ----------
    title : str
    cuts : int
        Number of cuts.
    cuts_with_signals : int
    labels : dict of str to int
        ``"stable"``, ``"chatter"``, ``"unknown"`` counts.
    frfs : list of str
        ``"id: response/excitation, n lines, f1-f2 Hz"`` per FRF.
    channels : dict of str to int
        How many cuts record each channel.
    duration_s : tuple of float
        Shortest and longest recording [s] (empty without signals).
    workpieces : list of str
    temperatures_degc : list of float
        Distinct workpiece temperatures of the cuts [degC].
    """

    title: str
    cuts: int
    cuts_with_signals: int
    labels: dict[str, int]
    frfs: list[str]
    channels: dict[str, int]
    duration_s: tuple[float, ...]
    workpieces: list[str]
    temperatures_degc: list[float]

    def lines(self) -> list[str]:
        """Human-readable lines."""
        out = [f"campaign: {self.title or '(untitled)'}"]
        lab = ", ".join(f"{k} {v}" for k, v in self.labels.items())
        out.append(f"cuts: {self.cuts} ({lab}); with signals: {self.cuts_with_signals}")
        if self.duration_s:
            out.append(f"recording durations: {self.duration_s[0]:.3g}-{self.duration_s[1]:.3g} s")
        if self.channels:
            out.append("channels: " + ", ".join(f"{k} ({v} cuts)" for k, v in self.channels.items()))
        out.append(f"frfs: {len(self.frfs)}")
        out += [f"  {f}" for f in self.frfs]
        out.append("workpieces: " + (", ".join(self.workpieces) or "none"))
        if self.temperatures_degc:
            out.append("workpiece temperatures: " + ", ".join(f"{t:g}" for t in self.temperatures_degc) + " degC")
        return out


# ------------------------------------------------------------------------------------- sources
class _Source(abc.ABC):
    """Read-only access to the files of a campaign by relative POSIX path."""

    @abc.abstractmethod
    def read(self, rel: str) -> bytes:
        """The bytes of the file at ``rel``."""


class _FolderSource(_Source):
    def __init__(self, root: Path):
        self.root = root.resolve()

    def read(self, rel: str) -> bytes:
        p = (self.root / rel).resolve()
        if self.root not in p.parents and p != self.root:
            raise FileNotFoundError(rel)
        return p.read_bytes()


class _ZipSource(_Source):
    def __init__(self, zf: zipfile.ZipFile):
        self.zf = zf
        names = [n for n in zf.namelist() if not n.endswith("/")]
        total = sum(i.file_size for i in zf.infolist())
        if total > MAX_UNPACKED:
            raise CampaignError([Problem("(zip)", "", f"unpacks to {total} bytes, expected at most {MAX_UNPACKED}")])
        # a zip of the folder holds ``name/campaign.json``; a zip of its content holds ``campaign.json``
        roots = [n[: -len(CAMPAIGN_FILE)] for n in names if posixpath.basename(n) == CAMPAIGN_FILE]
        roots.sort(key=len)
        if not roots:
            raise CampaignError([Problem(CAMPAIGN_FILE, "", "missing: the zip holds no campaign.json")])
        self.prefix = roots[0]
        self.names = set(names)

    def read(self, rel: str) -> bytes:
        name = self.prefix + rel
        if name not in self.names:
            raise FileNotFoundError(rel)
        return self.zf.read(name)


def _safe_rel(rel: str) -> bool:
    if rel.startswith(("/", "\\")) or ":" in rel:
        return False
    norm = posixpath.normpath(rel)
    return not (norm == ".." or norm.startswith("../"))


# --------------------------------------------------------------------------------------- read
def read_campaign(source: str | os.PathLike | bytes | BinaryIO) -> CampaignData:
    """Read a campaign folder, a ``.zip`` file, zip bytes or a binary file object holding a zip.

    Parameters
    ----------
    source : path, bytes or binary file
        Folder holding ``campaign.json``, the path of a zip, or the zip itself.

    Returns
    -------
    CampaignData

    Raises
    ------
    CampaignError
        With every problem found, each naming its file and line or JSON path.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        return _read_zip(io.BytesIO(bytes(source)))
    if hasattr(source, "read"):
        return _read_zip(source)
    path = Path(source)
    if path.is_dir():
        return _read_from(_FolderSource(path))
    if path.is_file():
        if path.name == CAMPAIGN_FILE:
            return _read_from(_FolderSource(path.parent))
        return _read_zip(path)
    raise CampaignError([Problem(str(path), "", "no such folder or zip file")])


def _read_zip(fileobj) -> CampaignData:
    try:
        with zipfile.ZipFile(fileobj) as zf:
            return _read_from(_ZipSource(zf))
    except zipfile.BadZipFile as exc:
        raise CampaignError([Problem("(zip)", "", f"not a zip file ({exc}), expected a folder or a .zip")]) from None


def _json_path(loc: tuple) -> str:
    out = ""
    for p in loc:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(document)"


def _read_from(src: _Source) -> CampaignData:
    try:
        raw = src.read(CAMPAIGN_FILE)
    except (FileNotFoundError, IsADirectoryError):
        raise CampaignError([Problem(CAMPAIGN_FILE, "", "missing, expected the campaign description")]) from None
    try:
        text = raw.decode("utf-8-sig")
        doc = json.loads(text)
    except UnicodeDecodeError:
        raise CampaignError([Problem(CAMPAIGN_FILE, "", "not UTF-8 text")]) from None
    except json.JSONDecodeError as exc:
        raise CampaignError(
            [Problem(CAMPAIGN_FILE, f"line {exc.lineno}, column {exc.colno}", f"not valid JSON ({exc.msg})")]
        ) from None
    if not isinstance(doc, dict):
        raise CampaignError([Problem(CAMPAIGN_FILE, "(document)", "expected a JSON object")])
    try:
        camp = Campaign.model_validate(doc)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            msg = e["msg"].removeprefix("Value error, ")
            got = e.get("input")
            shown = "" if isinstance(got, (dict, list)) else f" (got {json.dumps(got, default=str)[:60]})"
            loc = tuple(e["loc"])
            problems.append(Problem(CAMPAIGN_FILE, _json_path(loc), msg + shown))
        # the cross-references too, so that one check lists every problem
        reported = {p.where for p in problems}
        problems += [Problem(CAMPAIGN_FILE, path, m) for path, m in reference_problems(doc) if path not in reported]
        raise CampaignError(with_lines(problems, CAMPAIGN_FILE, text)) from None

    problems = [Problem(CAMPAIGN_FILE, p, m) for p, m in consistency_problems(camp)]
    frfs: dict[str, model.Frf] = {}
    for i, f in enumerate(camp.frfs):
        data = _fetch(src, f.file, f"frfs[{i}].file", problems)
        if data is None:
            continue
        ext = posixpath.splitext(f.file)[1].lower()
        fmt = FRF_FORMATS.get(ext)
        if fmt is None:
            problems.append(Problem(CAMPAIGN_FILE, f"frfs[{i}].file", f"extension {ext!r}, expected one of {sorted(FRF_FORMATS)}"))
            continue
        try:
            reader = read_frf_csv if fmt == "csv" else read_frf_uff
            freq, g = reader(data, f.file, f.quantity)
        except FileProblems as fp:
            problems += fp.problems
            continue
        frfs[f.id] = model.Frf(excitation=f.excitation, response=f.response, freq=freq, receptance=g)

    recordings: dict[str, Recording] = {}
    for i, cut in enumerate(camp.cuts):
        if cut.signals is None:
            continue
        ext = posixpath.splitext(cut.signals.file)[1].lower()
        if ext not in SIGNAL_FORMATS:
            problems.append(
                Problem(CAMPAIGN_FILE, f"cuts[{i}].signals.file", f"extension {ext!r}, expected one of {sorted(SIGNAL_FORMATS)}")
            )
            continue
        data = _fetch(src, cut.signals.file, f"cuts[{i}].signals.file", problems)
        if data is None:
            continue
        try:
            channels = read_signals(data, cut.signals.file)
        except FileProblems as fp:
            problems += fp.problems
            continue
        recordings[cut.id] = Recording(sample_rate=cut.signals.sample_rate_hz, channels=channels)
    if problems:
        raise CampaignError(with_lines(problems, CAMPAIGN_FILE, text))
    return CampaignData(campaign=camp, frfs=frfs, recordings=recordings)


def _fetch(src: _Source, rel: str, where: str, problems: list[Problem]) -> bytes | None:
    if not _safe_rel(rel):
        problems.append(Problem(CAMPAIGN_FILE, where, f"{rel!r} leaves the campaign folder, expected a relative path inside it"))
        return None
    try:
        return src.read(rel)
    except (FileNotFoundError, IsADirectoryError, KeyError):
        problems.append(Problem(CAMPAIGN_FILE, where, f"file {rel!r} not found in the campaign"))
    except OSError as exc:
        problems.append(Problem(CAMPAIGN_FILE, where, f"file {rel!r} cannot be read ({exc.strerror or exc})"))
    return None


def summarize(data: CampaignData) -> CampaignSummary:
    """Counts, channels, durations and labels of a campaign that loaded."""
    c = data.campaign
    labels = Counter(cut.label or "unknown" for cut in c.cuts)
    chans: Counter = Counter()
    for r in data.recordings.values():
        chans.update(r.channels.keys())
    durs = [r.duration for r in data.recordings.values()]
    frfs = []
    for f in c.frfs:
        m = data.frfs[f.id]
        at = "" if f.axes_mm is None else " at " + ", ".join(f"{a} = {v:g}" for a, v in sorted(f.axes_mm.items())) + " mm"
        frfs.append(
            f"{f.id}: {f.location} {f.response}/{f.excitation}, {m.freq.size} lines, "
            f"{m.freq[0]:g}-{m.freq[-1]:g} Hz ({f.quantity} in {f.file}){at}"
        )
    temps = sorted({t for t in (_temperature(c, cut) for cut in c.cuts) if t is not None})
    return CampaignSummary(
        title=c.title,
        cuts=len(c.cuts),
        cuts_with_signals=len(data.recordings),
        labels={k: labels.get(k, 0) for k in ("stable", "chatter", "unknown")},
        frfs=frfs,
        channels=dict(sorted(chans.items())),
        duration_s=(min(durs), max(durs)) if durs else (),
        workpieces=sorted(c.workpieces),
        temperatures_degc=temps,
    )


def _temperature(c: Campaign, cut) -> float | None:
    if cut.workpiece_temperature_degc is not None:
        return cut.workpiece_temperature_degc
    return None if c.model is None else c.model.operation.workpiece_temperature_degc


# -------------------------------------------------------------------------------------- write
def campaign_files(data: CampaignData) -> dict[str, bytes]:
    """Every file of a campaign as relative path -> bytes (``campaign.json`` included)."""
    c = data.campaign
    files: dict[str, bytes] = {
        CAMPAIGN_FILE: (c.model_dump_json(indent=1, exclude_none=False) + "\n").encode("utf-8")
    }
    for f in c.frfs:
        m = data.frfs[f.id]
        ext = posixpath.splitext(f.file)[1].lower()
        if FRF_FORMATS.get(ext) == "uff":
            files[f.file] = write_frf_uff(m.freq, m.receptance, f.excitation, f.response, f.quantity, f.id)
        else:
            files[f.file] = write_frf_csv(m.freq, m.receptance, f.quantity)
    for cut in c.cuts:
        if cut.signals is None:
            continue
        r = data.recordings[cut.id]
        files[cut.signals.file] = write_signals(r.channels, r.sample_rate, cut.signals.file)
    return files


def write_campaign(data: CampaignData, target: str | os.PathLike) -> Path:
    """Write a campaign as a folder, or as a zip when ``target`` ends in ``.zip``.

    The files are written to a temporary sibling and renamed into place, so ``target`` holds
    either the previous content or the complete new campaign.

    Returns
    -------
    Path
        ``target``.
    """
    target = Path(target)
    files = campaign_files(data)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.suffix.lower() == ".zip":
        tmp = target.with_name(f".{target.name}.tmp")
        tmp.write_bytes(campaign_zip_bytes(files))
        tmp.replace(target)
        return target
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for rel, blob in files.items():
            p = tmpdir / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(blob)
        if target.exists():
            old = target.with_name(f".{target.name}.old")
            if old.exists():
                shutil.rmtree(old)
            target.replace(old)
            tmpdir.replace(target)
            shutil.rmtree(old)
        else:
            tmpdir.replace(target)
    except BaseException:
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    return target


def campaign_zip_bytes(files: dict[str, bytes] | CampaignData) -> bytes:
    """A zip (deflated) of a campaign's files, ``campaign.json`` at its root."""
    if isinstance(files, CampaignData):
        files = campaign_files(files)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for rel, blob in files.items():
            zf.writestr(rel, blob)
    return buf.getvalue()

