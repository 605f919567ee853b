"""Frequency-response files: CSV (``frequency_hz,real_m_per_n,imag_m_per_n``) and Universal File
Format dataset 58 (``.uff``/``.unv``, via pyuff), read to receptance [m/N].

The CSV header carries the unit of the values, so a file whose unit disagrees with the campaign's
``quantity`` is caught instead of silently mis-scaled: ``m_per_n`` (receptance),
``m_per_s_per_n`` (mobility), ``m_per_s2_per_n`` (accelerance).
"""

from __future__ import annotations

import io
import os
import tempfile

import numpy as np

from .problems import FileProblems, Problem

#: unit suffix of the CSV value columns for each quantity
CSV_UNITS = {"receptance": "m_per_n", "mobility": "m_per_s_per_n", "accelerance": "m_per_s2_per_n"}
#: UFF58 ordinate specific data type of each quantity (8 displacement, 11 velocity, 12 acceleration)
UFF_ORDINATE = {"receptance": 8, "mobility": 11, "accelerance": 12}
_UFF_QUANTITY = {v: k for k, v in UFF_ORDINATE.items()}
_DIR_CODE = {"x": 1, "y": 2, "z": 3}


def to_receptance(freq: np.ndarray, values: np.ndarray, quantity: str) -> np.ndarray:
    """Receptance from mobility (divide by i w) or accelerance (divide by -w^2).

    Parameters
    ----------
    freq : ndarray
        Frequencies [Hz] (> 0 for mobility and accelerance).
    values : ndarray of complex
        FRF in the unit of ``quantity``.
    quantity : str
        ``"receptance"``, ``"mobility"`` or ``"accelerance"``.

    Returns
    -------
    ndarray of complex
        Receptance [m/N].
    """
    w = 2 * np.pi * np.asarray(freq, dtype=float)
    if quantity == "receptance":
        return np.asarray(values, dtype=complex)
    if quantity == "mobility":
        return np.asarray(values, dtype=complex) / (1j * w)
    return np.asarray(values, dtype=complex) / (-(w**2))


def from_receptance(freq: np.ndarray, receptance: np.ndarray, quantity: str) -> np.ndarray:
    """Inverse of :func:`to_receptance`."""
    w = 2 * np.pi * np.asarray(freq, dtype=float)
    if quantity == "receptance":
        return np.asarray(receptance, dtype=complex)
    if quantity == "mobility":
        return np.asarray(receptance, dtype=complex) * (1j * w)
    return np.asarray(receptance, dtype=complex) * (-(w**2))


def _check_axis(name: str, freq: np.ndarray, values: np.ndarray, quantity: str) -> list[Problem]:
    out = []
    if freq.size < 2:
        out.append(Problem(name, "", f"got {freq.size} frequency lines, expected at least 2"))
        return out
    if np.any(np.diff(freq) <= 0):
        k = int(np.argmax(np.diff(freq) <= 0)) + 1
        out.append(Problem(name, f"point {k + 1}", "frequencies must increase strictly"))
    if np.any(freq < 0):
        out.append(Problem(name, "", "negative frequency, expected >= 0 Hz"))
    if quantity != "receptance" and np.any(freq <= 0):
        out.append(Problem(name, "", f"frequency 0 Hz cannot be converted from {quantity} to receptance"))
    if not np.all(np.isfinite(values)):
        k = int(np.argmax(~np.isfinite(values)))
        out.append(Problem(name, f"point {k + 1}", "non-finite FRF value, expected finite numbers"))
    return out


def read_frf_csv(data: bytes, name: str, quantity: str = "receptance") -> tuple[np.ndarray, np.ndarray]:
    """Read an FRF CSV file.

    Parameters
    ----------
    data : bytes
        File content.
    name : str
        File name used in problem messages.
    quantity : str
        Quantity the campaign says the file holds; the header must carry its unit.

    Returns
    -------
    freq : ndarray
        [Hz].
    receptance : ndarray of complex
        [m/N].

    Raises
    ------
    FileProblems
        With every problem found (line numbers are 1-based, the header is line 1).
    """
    unit = CSV_UNITS[quantity]
    expected = ["frequency_hz", f"real_{unit}", f"imag_{unit}"]
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FileProblems([Problem(name, "", "not UTF-8 text, expected a CSV file")]) from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise FileProblems([Problem(name, "", "empty file, expected header " + ",".join(expected))])
    header = [h.strip() for h in lines[0].split(",")]
    problems: list[Problem] = []
    if header != expected:
        hint = ""
        for q, u in CSV_UNITS.items():
            if header == ["frequency_hz", f"real_{u}", f"imag_{u}"]:
                hint = f" (the header is in {q} units but the campaign says quantity {quantity!r})"
        raise FileProblems(
            [Problem(name, "line 1", f"header {','.join(header)!r}, expected {','.join(expected)!r}{hint}")]
        )
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != 3:
            problems.append(Problem(name, f"line {i}", f"got {len(cells)} cells, expected 3"))
            continue
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            problems.append(Problem(name, f"line {i}", f"non-numeric cell in {line.strip()!r}"))
            continue
        if not all(np.isfinite(vals)):
            problems.append(Problem(name, f"line {i}", "non-finite value (NaN or inf), expected a finite number"))
            continue
        rows.append(vals)
        if len(problems) > 50:
            break
    if problems:
        raise FileProblems(problems)
    arr = np.asarray(rows, dtype=float).reshape(-1, 3)
    freq = arr[:, 0]
    vals = arr[:, 1] + 1j * arr[:, 2]
    problems = _check_axis(name, freq, vals, quantity)
    if problems:
        raise FileProblems(problems)
    return freq, to_receptance(freq, vals, quantity)


def write_frf_csv(freq: np.ndarray, receptance: np.ndarray, quantity: str = "receptance") -> bytes:
    """An FRF CSV file holding ``receptance`` [m/N] converted to ``quantity``, at full precision."""
    unit = CSV_UNITS[quantity]
    vals = from_receptance(freq, receptance, quantity)
    buf = io.StringIO()
    buf.write(f"frequency_hz,real_{unit},imag_{unit}\n")
    for f, v in zip(np.asarray(freq, dtype=float), vals):
        buf.write(f"{float(f)!r},{float(v.real)!r},{float(v.imag)!r}\n")
    return buf.getvalue().encode("utf-8")


def read_frf_uff(data: bytes, name: str, quantity: str = "receptance") -> tuple[np.ndarray, np.ndarray]:
    """Read the first dataset 58 (function type 4, FRF) of a Universal File.

    The quantity comes from the ordinate data type of the file (8, 11, 12) when it states one and
    must then agree with the campaign's ``quantity``. Values are taken as SI.

    Returns
    -------
    freq : ndarray
        [Hz].
    receptance : ndarray of complex
        [m/N].
    """
    import pyuff

    if not data.strip():
        raise FileProblems([Problem(name, "", "empty file, expected a Universal File dataset 58")])
    fd, tmp = tempfile.mkstemp(suffix=".uff")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        try:
            sets = pyuff.UFF(tmp).read_sets()
        except Exception as exc:  # pyuff raises bare Exceptions of several kinds on malformed files
            raise FileProblems([Problem(name, "", f"not a readable Universal File ({exc})")]) from None
    finally:
        os.unlink(tmp)
    if isinstance(sets, dict):
        sets = [sets]
    frfs = [s for s in sets if s.get("type") == 58]
    if not frfs:
        raise FileProblems([Problem(name, "", "no dataset 58 found, expected a frequency-response dataset")])
    s = frfs[0]
    problems = []
    if s.get("func_type") not in (4, None):
        problems.append(Problem(name, "dataset 58, record 6", f"function type {s.get('func_type')}, expected 4 (FRF)"))
    ordinate = s.get("ordinate_spec_data_type")
    if ordinate in _UFF_QUANTITY and _UFF_QUANTITY[ordinate] != quantity:
        problems.append(
            Problem(name, "dataset 58, record 9",
                    f"ordinate data type {ordinate} ({_UFF_QUANTITY[ordinate]}), but the campaign says quantity {quantity!r}")
        )
    freq = np.asarray(s.get("x", []), dtype=float).ravel()
    vals = np.asarray(s.get("data", []), dtype=complex).ravel()
    if freq.size != vals.size:
        problems.append(Problem(name, "dataset 58", f"{freq.size} abscissa values for {vals.size} ordinates"))
    if problems:
        raise FileProblems(problems)
    problems = _check_axis(name, freq, vals, quantity)
    if problems:
        raise FileProblems(problems)
    return freq, to_receptance(freq, vals, quantity)


def write_frf_uff(
    freq: np.ndarray,
    receptance: np.ndarray,
    excitation: str,
    response: str,
    quantity: str = "receptance",
    description: str = "millstab FRF",
) -> bytes:
    """A Universal File holding one dataset 58 (FRF, double precision ASCII).

    The abscissa must be evenly spaced, as dataset 58 stores it as start and increment.
    """
    import pyuff

    freq = np.asarray(freq, dtype=float)
    step = np.diff(freq)
    if freq.size < 2 or not np.allclose(step, step[0], rtol=1e-9, atol=0):
        raise ValueError("dataset 58 needs evenly spaced frequencies")
    d = pyuff.prepare_58(
        binary=0,
        id1=description,
        func_type=4,
        rsp_node=1,
        rsp_dir=_DIR_CODE[response],
        ref_node=1,
        ref_dir=_DIR_CODE[excitation],
        data=from_receptance(freq, receptance, quantity),
        x=freq,
        abscissa_spec_data_type=18,
        ordinate_spec_data_type=UFF_ORDINATE[quantity],
        orddenom_spec_data_type=13,
    )
    fd, tmp = tempfile.mkstemp(suffix=".uff")
    os.close(fd)
    os.unlink(tmp)
    try:
        pyuff.UFF(tmp).write_sets([d], mode="overwrite")
        with open(tmp, "rb") as fh:
            return fh.read()
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
