"""Wire models of the campaign format (``millstab.campaign/1``, ``docs/spec/campaign.md``).

Field names carry their unit; unknown fields are rejected except in the free-form workpiece
descriptions, whose purpose is to hold whatever geometry the engineer noted.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .. import spec
from ..spec import NotBool

CAMPAIGN_FORMAT = "millstab.campaign/1"

#: channel names with a fixed meaning and unit (campaign.md); others are kept and ignored
KNOWN_CHANNELS = ("Fx_N", "Fy_N", "Fz_N", "ax_m_per_s2", "ay_m_per_s2", "mic_Pa")

RelPath = Annotated[str, Field(min_length=1, max_length=500, pattern=r"^[^\\:*?\"<>|]+$")]
Ident = Annotated[str, Field(min_length=1, max_length=200)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class NominalModel(_Model):
    """What the engineer believed before cutting: a system and the default operation."""

    system: spec.System
    operation: spec.Operation

    @model_validator(mode="after")
    def _pair(self) -> "NominalModel":
        spec._check_pair(self.system, self.operation)
        return self


class WorkpieceVariant(BaseModel):
    """A workpiece variant; free-form fields (``bar_height_mm``, ...) describe its geometry."""

    model_config = ConfigDict(extra="allow", frozen=True)

    description: str = Field("", description="What the workpiece is.")


class FrfEntry(_Model):
    """A measured frequency-response function named by ``campaign.json``."""

    id: Ident
    location: str = Field("tool", description='Measurement point ("tool" = tool centre point).')
    excitation: Literal["x", "y", "z"] = Field(description="Direction of the applied force.")
    response: Literal["x", "y", "z"] = Field(description="Direction of the measured response.")
    file: RelPath = Field(description="CSV or UFF58 file, relative to the campaign folder.")
    quantity: Literal["receptance", "mobility", "accelerance"] = Field(
        "receptance", description="What the file holds; converted to receptance on reading."
    )


class SignalsEntry(_Model):
    """Recorded signals of a cut."""

    file: RelPath = Field(description="CSV, HDF5 (.h5/.hdf5) or TDMS file, relative to the campaign.")
    sample_rate_hz: Annotated[float, Field(gt=0, le=1e8, allow_inf_nan=False), NotBool] = Field(
        description="Sampling rate [Hz]; sample i is at time i / sample_rate_hz."
    )


class CutEntry(_Model):
    """One cut: its parameters (overriding the default operation), signals and label."""

    id: Ident
    spindle_speed_rpm: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False), NotBool]
    axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool]
    radial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] | None = None
    feed_per_tooth_mm: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False), NotBool] | None = None
    milling: Literal["down", "up"] | None = None
    workpiece: Ident | None = None
    workpiece_temperature_degc: Annotated[float, Field(gt=-273.15, le=2000, allow_inf_nan=False), NotBool] | None = None
    signals: SignalsEntry | None = None
    label: Literal["stable", "chatter"] | None = None
    chatter_frequency_hz: Annotated[float, Field(gt=0, le=1e7, allow_inf_nan=False), NotBool] | None = None


class Campaign(_Model):
    """A campaign (``millstab.campaign/1``): nominal model, FRFs, cuts."""

    format: Literal["millstab.campaign/1"] = CAMPAIGN_FORMAT
    title: str = ""
    model: NominalModel | None = Field(None, description="Nominal model (system + default operation).")
    workpieces: dict[Ident, WorkpieceVariant] = Field(default_factory=dict)
    frfs: list[FrfEntry] = Field(default_factory=list, max_length=10000)
    cuts: list[CutEntry] = Field(default_factory=list, max_length=100000)

    def operation_of(self, cut: CutEntry) -> spec.Operation | None:
        """The default operation with the fields given on ``cut`` overriding it (None without a
        complete operation)."""
        base: dict[str, Any] = {} if self.model is None else self.model.operation.model_dump()
        for name in ("radial_depth_mm", "feed_per_tooth_mm", "milling", "workpiece_temperature_degc"):
            v = getattr(cut, name)
            if v is not None:
                base[name] = v
        try:
            return spec.Operation.model_validate(base)
        except ValueError:
            return None


def reference_problems(doc: dict) -> list[tuple[str, str]]:
    """Duplicate ids and unknown workpieces of a campaign document, read from the raw JSON, so
    that they are reported together with its schema problems: ``(json path, message)`` pairs.
    Entries that are not objects, and ids that are not strings, are left to the schema."""
    out: list[tuple[str, str]] = []

    def entries(name: str) -> list[tuple[int, dict]]:
        items = doc.get(name)
        return [(i, e) for i, e in enumerate(items) if isinstance(e, dict)] if isinstance(items, list) else []

    for name in ("frfs", "cuts"):
        seen: dict[str, int] = {}
        for i, e in entries(name):
            ident = e.get("id")
            if not isinstance(ident, str):
                continue
            if ident in seen:
                out.append((f"{name}[{i}].id", f"duplicate id {ident!r} (also {name}[{seen[ident]}])"))
            else:
                seen[ident] = i
    workpieces = doc.get("workpieces")
    names = sorted(workpieces) if isinstance(workpieces, dict) else []
    for i, cut in entries("cuts"):
        ref = cut.get("workpiece")
        if isinstance(ref, str) and ref not in names:
            known = ", ".join(names) or "none defined"
            out.append((f"cuts[{i}].workpiece", f"got {ref!r}, expected one of the workpieces ({known})"))
    return out


def consistency_problems(c: Campaign) -> list[tuple[str, str]]:
    """Cross-field problems of a campaign that parsed: ``(json path, message)`` pairs."""
    doc = {"frfs": [{"id": f.id} for f in c.frfs], "workpieces": dict.fromkeys(c.workpieces),
           "cuts": [{"id": cut.id, "workpiece": cut.workpiece} for cut in c.cuts]}
    out = reference_problems(doc)
    diameter = None if c.model is None else c.model.system.tool.diameter_mm
    for i, cut in enumerate(c.cuts):
        if diameter is not None and cut.radial_depth_mm is not None and cut.radial_depth_mm > diameter * (1 + 1e-12):
            out.append(
                (f"cuts[{i}].radial_depth_mm",
                 f"got {cut.radial_depth_mm}, expected at most the tool diameter ({diameter})")
            )
        law = None if c.model is None else c.model.system.cutting.temperature_law
        if law is not None and cut.workpiece_temperature_degc is not None and cut.workpiece_temperature_degc <= 0:
            out.append(
                (f"cuts[{i}].workpiece_temperature_degc",
                 f"got {cut.workpiece_temperature_degc}, expected > 0 degC with a temperature_law")
            )
    return out
