"""Recorded signals of a cut: CSV (header of channel names, one row per sample), HDF5 (one 1-D
dataset per channel at the root, via h5py) and TDMS (one group, one channel per signal, as NI
acquisition writes it, via npTDMS).

Channel names carry their unit (``Fx_N``, ``ax_m_per_s2``, ``mic_Pa``); a known quantity with
another unit (``Fx_kN``) is rejected rather than misread by a factor of 1000.
"""

from __future__ import annotations

import io
import logging
import re
from dataclasses import dataclass, field

import numpy as np

from .models import KNOWN_CHANNELS
from .problems import FileProblems, Problem

#: formats by file extension
SIGNAL_FORMATS = {".csv": "csv", ".h5": "hdf5", ".hdf5": "hdf5", ".tdms": "tdms"}

_UNIT_OF = {"Fx": "N", "Fy": "N", "Fz": "N", "ax": "m_per_s2", "ay": "m_per_s2", "az": "m_per_s2", "mic": "Pa"}
_QUANTITY = re.compile(r"^(Fx|Fy|Fz|ax|ay|az|mic)(?:_(.*))?$")


@dataclass(frozen=True)
class Recording:
    """Signals of one cut.

    Parameters
    ----------
    sample_rate : float
        Sampling rate [Hz].
    channels : dict of str to ndarray
        Samples per channel, in the unit its name carries (``Fx_N`` in N).
    zero_offsets : dict of str to float, optional
        Offsets subtracted from the channels they name, where their zero was estimated from the
        recording (:func:`solver.identify.baseline.remove_baselines`); None: as recorded.
    """

    sample_rate: float
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    zero_offsets: dict[str, float] | None = None

    @property
    def samples(self) -> int:
        """Number of samples per channel."""
        return int(next(iter(self.channels.values())).size) if self.channels else 0

    @property
    def duration(self) -> float:
        """Recording length [s]."""
        return self.samples / self.sample_rate


def _check_names(names: list[str], name: str) -> list[Problem]:
    out = []
    seen = set()
    for n in names:
        if not n:
            out.append(Problem(name, "header", "empty channel name"))
            continue
        if n in seen:
            out.append(Problem(name, "header", f"duplicate channel {n!r}"))
        seen.add(n)
        m = _QUANTITY.match(n)
        if m and n not in KNOWN_CHANNELS:
            q, unit = m.group(1), m.group(2)
            want = f"{q}_{_UNIT_OF[q]}"
            out.append(Problem(name, "header", f"channel {n!r} has unit {unit!r}, expected {want!r}"))
    return out


def _check_columns(channels: dict[str, np.ndarray], name: str) -> list[Problem]:
    out = []
    if not channels:
        return [Problem(name, "", "no channels, expected at least one (Fx_N, Fy_N, ...)")]
    lengths = {k: v.size for k, v in channels.items()}
    if len(set(lengths.values())) > 1:
        out.append(Problem(name, "", f"channels of different lengths {lengths}, expected equal lengths"))
    for k, v in channels.items():
        if v.size < 2:
            out.append(Problem(name, f"channel {k}", f"got {v.size} samples, expected at least 2"))
        elif not np.all(np.isfinite(v)):
            i = int(np.argmax(~np.isfinite(v)))
            out.append(Problem(name, f"channel {k}, sample {i}", "non-finite value (NaN or inf)"))
    return out


def read_signals_csv(data: bytes, name: str) -> dict[str, np.ndarray]:
    """Read a signals CSV (header line of channel names; line numbers in problems are 1-based)."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FileProblems([Problem(name, "", "not UTF-8 text, expected a CSV file")]) from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise FileProblems([Problem(name, "", "empty file, expected a header of channel names")])
    names = [h.strip() for h in lines[0].split(",")]
    problems = _check_names(names, name)
    if any(_is_number(n) for n in names):
        problems.append(Problem(name, "line 1", "header holds numbers, expected channel names (Fx_N, ...)"))
    if problems:
        raise FileProblems(problems)
    ncol = len(names)
    body = [ln for ln in lines[1:]]
    # a fast path for clean files; the slow path below finds the offending lines
    try:
        if not any(ln.strip() for ln in body):
            raise ValueError("no samples")
        arr = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2, dtype=float)
        if arr.shape[1] != ncol and arr.size:
            raise ValueError
        ok = arr.size > 0 and np.all(np.isfinite(arr))
    except ValueError:
        ok = False
    if not ok:
        for i, line in enumerate(body, start=2):
            if not line.strip():
                continue
            cells = line.split(",")
            if len(cells) != ncol:
                problems.append(Problem(name, f"line {i}", f"got {len(cells)} cells, expected {ncol}"))
            else:
                try:
                    vals = [float(c) for c in cells]
                except ValueError:
                    problems.append(Problem(name, f"line {i}", f"non-numeric cell in {line.strip()[:60]!r}"))
                else:
                    if not all(np.isfinite(vals)):
                        problems.append(Problem(name, f"line {i}", "non-finite value (NaN or inf)"))
            if len(problems) >= 50:
                problems.append(Problem(name, "", "more problems not listed"))
                break
        if not problems:
            problems.append(Problem(name, "", "no samples after the header"))
        raise FileProblems(problems)
    channels = {n: np.ascontiguousarray(arr[:, j]) for j, n in enumerate(names)}
    problems = _check_columns(channels, name)
    if problems:
        raise FileProblems(problems)
    return channels


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def write_signals_csv(channels: dict[str, np.ndarray]) -> bytes:
    """A signals CSV at full double precision."""
    names = list(channels)
    arr = np.column_stack([np.asarray(channels[n], dtype=float) for n in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, arr, delimiter=",", fmt="%.17g")
    return buf.getvalue().encode("utf-8")


def read_signals_hdf5(data: bytes, name: str) -> dict[str, np.ndarray]:
    """Read signals from HDF5: every 1-D numeric dataset at the root is a channel."""
    import h5py

    if not data:
        raise FileProblems([Problem(name, "", "empty file, expected HDF5")])
    try:
        with h5py.File(io.BytesIO(data), "r") as h5:
            channels = {}
            problems = _check_names(list(h5.keys()), name)
            for key, obj in h5.items():
                if not isinstance(obj, h5py.Dataset):
                    continue
                if obj.ndim != 1 or obj.dtype.kind not in "fiu":
                    problems.append(Problem(name, f"/{key}", f"dataset of shape {obj.shape} and type {obj.dtype}, expected a 1-D numeric channel"))
                    continue
                channels[key] = np.asarray(obj[()], dtype=float)
    except OSError as exc:
        raise FileProblems([Problem(name, "", f"not a readable HDF5 file ({exc})")]) from None
    problems += _check_columns(channels, name)
    if problems:
        raise FileProblems(problems)
    return channels


def write_signals_hdf5(channels: dict[str, np.ndarray], sample_rate: float) -> bytes:
    """HDF5 bytes: one dataset per channel at the root, ``sample_rate_hz`` as a root attribute."""
    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as h5:
        h5.attrs["sample_rate_hz"] = float(sample_rate)
        for n, v in channels.items():
            h5.create_dataset(n, data=np.asarray(v, dtype=float))
    return buf.getvalue()


def read_signals_tdms(data: bytes, name: str) -> dict[str, np.ndarray]:
    """Read signals from TDMS: the channels of the first group that has any."""
    from nptdms import TdmsFile

    if not data:
        raise FileProblems([Problem(name, "", "empty file, expected TDMS")])
    # npTDMS reads what it can of a truncated file and only logs a warning: catch it, so a cut
    # short file is rejected instead of imported in part
    warnings_seen: list[str] = []

    class _Catch(logging.Handler):
        def emit(self, record):
            warnings_seen.append(record.getMessage())

    catcher = _Catch(level=logging.WARNING)
    log = logging.getLogger("nptdms")
    log.addHandler(catcher)
    propagate, log.propagate = log.propagate, False
    try:
        try:
            tdms = TdmsFile.read(io.BytesIO(data))
        finally:
            log.removeHandler(catcher)
            log.propagate = propagate
        if warnings_seen:
            raise FileProblems([Problem(name, "", f"truncated or damaged TDMS file ({warnings_seen[0]})")])
        groups = [g for g in tdms.groups() if g.channels()]
        if not groups:
            raise FileProblems([Problem(name, "", "no channels, expected a group with channels Fx_N, ...")])
        grp = groups[0]
        names = [c.name for c in grp.channels()]
        problems = _check_names(names, name)
        channels = {}
        for c in grp.channels():
            v = c[:]
            if v.dtype.kind not in "fiu":
                problems.append(Problem(name, f"channel {c.name}", f"type {v.dtype}, expected numbers"))
                continue
            channels[c.name] = np.asarray(v, dtype=float)
    except FileProblems:
        raise
    except Exception as exc:  # npTDMS raises ValueError, KeyError, EOFError... on malformed files
        raise FileProblems([Problem(name, "", f"not a readable TDMS file ({type(exc).__name__}: {exc})")]) from None
    problems += _check_columns(channels, name)
    if problems:
        raise FileProblems(problems)
    return channels


def write_signals_tdms(channels: dict[str, np.ndarray], sample_rate: float) -> bytes:
    """TDMS bytes: group ``signals``, one channel per signal with ``wf_increment`` = 1/rate."""
    from nptdms import ChannelObject, TdmsWriter

    buf = io.BytesIO()
    with TdmsWriter(buf) as w:
        w.write_segment(
            [
                ChannelObject("signals", n, np.asarray(v, dtype=float), properties={"wf_increment": 1.0 / sample_rate})
                for n, v in channels.items()
            ]
        )
    return buf.getvalue()


def read_signals(data: bytes, name: str) -> dict[str, np.ndarray]:
    """Read a signals file, choosing the format by the extension of ``name``."""
    ext = "." + name.rsplit(".", 1)[-1].lower() if "." in name else ""
    fmt = SIGNAL_FORMATS.get(ext)
    if fmt is None:
        raise FileProblems([Problem(name, "", f"unknown extension {ext!r}, expected one of {sorted(SIGNAL_FORMATS)}")])
    return {"csv": read_signals_csv, "hdf5": read_signals_hdf5, "tdms": read_signals_tdms}[fmt](data, name)


def write_signals(channels: dict[str, np.ndarray], sample_rate: float, name: str) -> bytes:
    """Bytes of a signals file in the format the extension of ``name`` names."""
    ext = "." + name.rsplit(".", 1)[-1].lower()
    fmt = SIGNAL_FORMATS.get(ext)
    if fmt == "csv":
        return write_signals_csv(channels)
    if fmt == "hdf5":
        return write_signals_hdf5(channels, sample_rate)
    if fmt == "tdms":
        return write_signals_tdms(channels, sample_rate)
    raise ValueError(f"unknown signals extension {ext!r}")
