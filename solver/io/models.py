"""Wire models of the campaign format (``millstab.campaign/1``, ``docs/spec/campaign.md``).

Field names carry their unit; unknown fields are rejected except in the free-form workpiece
descriptions, whose purpose is to hold whatever geometry the engineer noted.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .. import spec
from ..atlas.spec import MultibodySpec, Point3
from ..spec import FiniteFloat, NotBool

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
    axes_mm: dict[Literal["x", "y", "z"], FiniteFloat] | None = Field(
        None, description="Machine axis positions during the measurement [mm] (needs machine_multibody); "
        "axes not given are at 0.")
    body: Ident | None = Field(
        None, description="Body of machine_multibody that carries the measurement point; null: its tool_body.")
    point_mm: Point3 | None = Field(
        None, description="Measurement point at the home position of the axes [mm]; null: the tool point "
        "(when body is null or the tool body).")


class IdentifySettings(_Model):
    """What ``millstab identify`` fits beyond the defaults."""

    free_joint_parameters: list[Annotated[str, Field(min_length=3, max_length=200)]] | None = Field(
        None, min_length=1, max_length=600,
        description='Joint parameters of machine_multibody to fit, "<joint>.k<i>" (stiffness) or '
        '"<joint>.c<i>" (damping), i = 0-2 translations along x, y, z, 3-5 rotations about x, y, z; '
        "null: of every stiffness and damping of every joint, the subset that the FRFs determine at the "
        "nominal machine.")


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
    machine_multibody: MultibodySpec | None = Field(
        None, description="Nominal multi-body machine (the atlas's machine.multibody); with FRFs at axis "
        "positions, identify fits its joints.")
    identify: IdentifySettings | None = Field(None, description="Settings of the identification.")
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

    def free_joint_parameters(self) -> list[str]:
        """The candidate joint parameters of identify: those named in ``identify``, all of them
        fitted, else every stiffness and damping of every joint of ``machine_multibody``, of which
        identify fits the subset that the FRFs determine (empty without a machine)."""
        if self.machine_multibody is None:
            return []
        if self.identify is not None and self.identify.free_joint_parameters is not None:
            return list(self.identify.free_joint_parameters)
        return [f"{j.name}.{p}{i}" for j in self.machine_multibody.joints for p in "kc" for i in range(6)]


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
    return out + _multibody_problems(c)


def joint_parameter_problem(mb: MultibodySpec, key: str) -> str | None:
    """Why ``key`` is not a joint parameter of ``mb`` (None when it is)."""
    name, _, par = key.rpartition(".")
    joints = [j.name for j in mb.joints]
    if name not in joints:
        return f"got {key!r}, expected \"<joint>.k<0-5>\" or \"<joint>.c<0-5>\" with a joint of machine_multibody ({', '.join(joints)})"
    if len(par) != 2 or par[0] not in "kc" or par[1] not in "012345":
        return f"got {key!r}, expected the parameter k0-k5 (stiffness) or c0-c5 (damping) of joint {name!r}"
    return None


def _multibody_problems(c: Campaign) -> list[tuple[str, str]]:
    """FRFs at axis positions, measurement bodies and free joint parameters against the multi-body
    machine."""
    out: list[tuple[str, str]] = []
    mb = c.machine_multibody
    for i, f in enumerate(c.frfs):
        for name in ("axes_mm", "body", "point_mm"):
            if getattr(f, name) is not None and mb is None:
                out.append((f"frfs[{i}].{name}", f"got {getattr(f, name)!r}, expected a machine_multibody in the "
                            "campaign to place it"))
        if mb is None:
            continue
        moved = {a for part in (*mb.bodies, *mb.joints) for a in part.moves_with}
        for axis in sorted(f.axes_mm or {}):
            if axis not in moved:
                out.append((f"frfs[{i}].axes_mm.{axis}", f"got axis {axis!r}, expected one of the axes that move "
                            f"machine_multibody ({', '.join(sorted(moved)) or 'none'})"))
        bodies = [b.name for b in mb.bodies]
        if f.body is not None and f.body not in bodies:
            out.append((f"frfs[{i}].body", f"got {f.body!r}, expected a body of machine_multibody ({', '.join(bodies)})"))
        if f.body not in (None, mb.tool_body) and f.point_mm is None:
            out.append((f"frfs[{i}].point_mm", f"missing, expected the measurement point on body {f.body!r}"))
    free = c.identify.free_joint_parameters if c.identify is not None else None
    if free is not None and mb is None:
        out.append(("identify.free_joint_parameters", "given, expected a machine_multibody in the campaign"))
    elif free is not None:
        seen: set[str] = set()
        for i, key in enumerate(free):
            why = joint_parameter_problem(mb, key)
            if why is None and key in seen:
                why = f"duplicate parameter {key!r}"
            seen.add(key)
            if why is not None:
                out.append((f"identify.free_joint_parameters[{i}]", why))
    return out
