"""Joint identification of a campaign: the free joint parameters of its multi-body machine fitted
to the FRFs measured at several axis positions (:func:`~solver.dynamics.multibody.identify_joints`),
and the identified machine in the atlas's ``machine.multibody`` form.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..atlas.spec import MultibodySpec
from ..dynamics.multibody import (
    MAX_EVALUATIONS,
    MAX_IDENTIFIABLE,
    MIN_PIVOT_FRACTION,
    MeasuredPointFrf,
    identifiable_parameters,
    identify_joints,
)
from ..errors import InvalidInputError
from ..io.campaign import CampaignData

#: wire field of parameter ``k<i>`` / ``c<i>`` of a joint: (field, index in it, unit)
_FIELDS = {
    "k": (("stiffness_n_per_m", "N/m"), ("rotational_stiffness_nm_per_rad", "N m/rad")),
    "c": (("damping_ns_per_m", "N s/m"), ("rotational_damping_nms_per_rad", "N m s/rad")),
}


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class JointParameter(_Model):
    """One fitted joint parameter."""

    name: str = Field(description='"<joint>.k<i>" or "<joint>.c<i>" (i = 0-2 along x, y, z; 3-5 about x, y, z).')
    field: str = Field(description="Field of the joint in machine_multibody that holds it, with its index.")
    unit: str
    nominal: float = Field(description="Value in the campaign's machine_multibody.")
    identified: float
    relative_sd: float | None = Field(
        description="Standard deviation of log(identified) from the fit's Jacobian, about the relative "
        "standard deviation [-]; null: the FRFs do not determine it.")
    interval_95: list[float] | None = Field(
        description="95 % interval, exp(log(identified) ± 1.96 relative_sd); null with relative_sd.")


class JointsSection(_Model):
    """The joint parameters of the multi-body machine fitted to FRFs at several axis positions."""

    parameters: list[JointParameter]
    initial_cost: float = Field(description="RMS of the log-magnitude and phase residuals at the nominal model [-].")
    final_cost: float = Field(description="The same at the identified model [-].")
    evaluations: int = Field(description="Model evaluations of the fit.")
    converged: bool = Field(
        True, description="False when the fit stopped at its evaluation limit before converging: the "
        "parameters are its last iterate, not a minimum.")
    note: str | None = Field(None, description="Why the result needs care (an unconverged fit), else null.")
    free_selected: Literal["campaign", "identifiable subset"] = Field(
        "campaign", description='"campaign": the parameters named in identify.free_joint_parameters; '
        '"identifiable subset": the campaign names none, and the fit frees the joint stiffnesses and '
        "dampings that its FRFs determine at the nominal machine (QR with column pivoting of the "
        "residuals' Jacobian).")
    held_at_nominal: list[str] = Field(
        default_factory=list, description="The joint stiffnesses and dampings the identifiable subset "
        "left out, held at their nominal values; empty when the campaign names its free parameters.")
    frfs: list[str] = Field(description="Ids of the FRFs fitted.")
    positions: list[dict[str, float]] = Field(description="Distinct axis positions of those FRFs [mm].")
    multibody: MultibodySpec = Field(
        description="The machine with the identified parameters, ready for an atlas request's machine.multibody.")


def parameter_field(key: str) -> tuple[str, int, str]:
    """Wire field, index in it and unit of a joint parameter ``"<joint>.k<i>"``."""
    par = key.rpartition(".")[2]
    i = int(par[1])
    name, unit = _FIELDS[par[0]][i // 3]
    return name, i % 3, unit


def _with_values(mb: MultibodySpec, values: dict[str, float]) -> MultibodySpec:
    doc = mb.model_dump()
    joints = {j["name"]: j for j in doc["joints"]}
    for key, v in values.items():
        name, idx, _ = parameter_field(key)
        joints[key.rpartition(".")[0]][name][idx] = float(v)
    return MultibodySpec.model_validate(doc)


def identify_campaign_joints(data: CampaignData, max_evaluations: int | None = None) -> JointsSection | None:
    """Fit the free joint parameters of the campaign's ``machine_multibody`` to its FRFs that give
    the axis positions of their measurement (``frfs[].axes_mm``).

    Parameters
    ----------
    data : CampaignData
    max_evaluations : int, optional
        Evaluation limit of the fit (:func:`~solver.dynamics.multibody.identify_joints`); default
        ``MAX_EVALUATIONS``.

    Returns
    -------
    JointsSection or None
        None without a multi-body machine or without an FRF at axis positions.

    Raises
    ------
    InvalidInputError
        When a measured receptance is zero or not finite (the fit compares logarithms), or when
        the FRFs are sensitive to none of the joint parameters.

    Notes
    -----
    The measurement point of an FRF is its ``body`` and ``point_mm``, by default the machine's tool
    point. Parameters are searched in log scale from their nominal values; the fit minimises the
    log-magnitude and phase errors of every FRF at every frequency, so the FRFs weigh alike
    whatever their compliance.

    The free parameters are those of ``identify.free_joint_parameters``. When the campaign names
    none, the candidates are every stiffness and damping of every joint and the fit frees their
    identifiable subset (:func:`~solver.dynamics.multibody.identifiable_parameters`): in the
    order of a QR with column pivoting of the residuals' Jacobian in log(p) at the nominal
    machine, each parameter while its pivot is at least ``MIN_PIVOT_FRACTION`` (1e-2) of the
    largest, at most ``MAX_IDENTIFIABLE`` (24) of them; the others stay at their nominal values.
    """
    c = data.campaign
    mb = c.machine_multibody
    entries = [f for f in c.frfs if f.axes_mm is not None]
    if mb is None or not entries:
        return None
    model = mb.to_model()
    measurements = []
    for f in entries:
        body = f.body or mb.tool_body
        point = f.point_mm if f.point_mm is not None else mb.tool_point_mm
        frf = data.frfs[f.id]
        measurements.append(MeasuredPointFrf(
            body=body, point=tuple(v * 1e-3 for v in point), excitation=f.excitation, response=f.response,
            freq=np.asarray(frf.freq, float), receptance=np.asarray(frf.receptance, complex),
            positions={a: v * 1e-3 for a, v in f.axes_mm.items()},
        ))
    candidates = c.free_joint_parameters()
    named = c.identify is not None and c.identify.free_joint_parameters is not None
    held: list[str] = []
    if not named:
        selection = identifiable_parameters(model, measurements, candidates, MIN_PIVOT_FRACTION, MAX_IDENTIFIABLE)
        if not selection.free:
            raise InvalidInputError("frfs", "no sensitivity to any joint parameter",
                                    "FRFs that change with the joints of machine_multibody")
        free, held = selection.free, selection.held
    else:
        free = candidates
    limit = MAX_EVALUATIONS if max_evaluations is None else max_evaluations
    fit = identify_joints(model, measurements, free, max_evaluations=limit)
    params = []
    for key in free:
        name, idx, unit = parameter_field(key)
        sd = fit.log_sd.get(key, math.inf)
        ok = math.isfinite(sd) and 1.96 * sd < 700  # exp() of the interval stays finite
        v = fit.values[key]
        params.append(JointParameter(
            name=key, field=f"{name}[{idx}]", unit=unit, nominal=model.parameter(key), identified=v,
            relative_sd=sd if ok else None,
            interval_95=[v * math.exp(-1.96 * sd), v * math.exp(1.96 * sd)] if ok else None,
        ))
    positions: list[dict[str, float]] = []
    for f in entries:
        p = {a: float(v) for a, v in sorted(f.axes_mm.items())}
        if p not in positions:
            positions.append(p)
    note = None
    if not fit.converged:
        note = (f"the fit of {len(free)} joint parameters stopped at its limit of {limit} evaluations "
                f"before converging (cost {fit.initial_cost:.3g} -> {fit.final_cost:.3g}): the values are "
                "its last iterate; free fewer parameters in identify.free_joint_parameters")
    return JointsSection(
        parameters=params, initial_cost=fit.initial_cost, final_cost=fit.final_cost, evaluations=fit.evaluations,
        converged=fit.converged, note=note, free_selected="campaign" if named else "identifiable subset",
        held_at_nominal=held, frfs=[f.id for f in entries], positions=positions,
        multibody=_with_values(mb, fit.values),
    )


__all__ = ["JointParameter", "JointsSection", "identify_campaign_joints"]
