"""Mismatch discovery: where recordings and the nominal model differ, which physics the model
left out, fitted and selected (``millstab.diagnosis/1``)."""

from .report import DIAGNOSIS_FORMAT, EFFECTS, DiagnosisReport, diagnose, solve_diagnosis

__all__ = ["DIAGNOSIS_FORMAT", "EFFECTS", "DiagnosisReport", "diagnose", "solve_diagnosis"]
