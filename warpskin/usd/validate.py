"""Check written files with OpenUSD's own validators (``pxr.UsdValidation``)."""

from __future__ import annotations

import os
from dataclasses import dataclass

from pxr import Tf, Usd, UsdValidation

__all__ = ["ValidationIssue", "validate_file", "validate_stage"]


@dataclass(frozen=True)
class ValidationIssue:
    """One finding of a USD validator.

    Attributes:
        severity: ``"error"``, ``"warning"`` or ``"info"``.
        name: The validator's error name (e.g. ``MissingDefaultPrim``).
        message: USD's explanation.
    """

    severity: str
    name: str
    message: str

    def __str__(self) -> str:
        return f"{self.severity}: {self.name}: {self.message}"


_SEVERITY = {
    UsdValidation.ValidationErrorType.Error: "error",
    UsdValidation.ValidationErrorType.Warn: "warning",
    UsdValidation.ValidationErrorType.Info: "info",
}


def validate_stage(stage: Usd.Stage) -> list[ValidationIssue]:
    """Run every registered USD validator on ``stage``.

    Returns:
        The findings (empty for a clean stage); :attr:`ValidationIssue.severity` says which are
        errors.
    """
    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    issues = []
    for error in context.Validate(stage):
        if error.HasNoError():
            continue
        severity = _SEVERITY.get(error.GetType(), "none")
        if severity == "none":
            continue
        issues.append(ValidationIssue(severity, error.GetName(), error.GetMessage()))
    return issues


def validate_file(path: str | os.PathLike) -> list[ValidationIssue]:
    """Open the USD file at ``path`` and validate it (see :func:`validate_stage`)."""
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        reason = str(exc).strip().splitlines()[-1].strip() if str(exc).strip() else "unreadable"
        return [ValidationIssue("error", "CannotOpen", f"{path}: {reason}")]
    if stage is None:
        return [ValidationIssue("error", "CannotOpen", f"{path}: USD cannot open this file")]
    return validate_stage(stage)
