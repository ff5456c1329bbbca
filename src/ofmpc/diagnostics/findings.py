"""The report of a review: :class:`Finding` (one check) and :class:`Review` (all of them)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SEVERITIES", "Finding", "Review"]

SEVERITIES = ("info", "warning", "error")


@dataclass(frozen=True)
class Finding:
    """One check of :meth:`MPC.review`.

    Attributes
    ----------
    severity
        ``"info"`` (passed, or for information), ``"warning"`` or ``"error"``.
    name
        The check (unique within a review), e.g. ``"closed_loop_stability"``.
    message
        What was found and, when it did not pass, what to change.
    value
        The figure the check is based on (a condition number, a spectral radius, a
        rank, a number of moves), or ``None``.
    """

    severity: str
    name: str
    message: str
    value: float | None = None


@dataclass(frozen=True)
class Review:
    """The report of :meth:`MPC.review`: a list of findings, readable with ``print``."""

    title: str
    findings: tuple[Finding, ...]

    @property
    def errors(self) -> tuple[Finding, ...]:
        """The findings of severity ``"error"``, in order."""
        return tuple(f for f in self.findings if f.severity == "error")

    @property
    def warnings(self) -> tuple[Finding, ...]:
        """The findings of severity ``"warning"``, in order."""
        return tuple(f for f in self.findings if f.severity == "warning")

    @property
    def ok(self) -> bool:
        """True when no check gave an error (warnings allowed)."""
        return not self.errors

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the checks, in order (``review[name]`` gives one finding)."""
        return tuple(f.name for f in self.findings)

    def __getitem__(self, name: str) -> Finding:
        for f in self.findings:
            if f.name == name:
                return f
        raise KeyError(f"review: no check named {name!r}; checks: {list(self.names)}")

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __str__(self) -> str:
        ne, nw = len(self.errors), len(self.warnings)
        lines = [
            f"review of {self.title}: {ne} error{'s' * (ne != 1)}, "
            f"{nw} warning{'s' * (nw != 1)}, {len(self.findings) - ne - nw} passed"
        ]
        width = max((len(f.name) for f in self.findings), default=0)
        for f in self.findings:
            tag = "ok" if f.severity == "info" else f.severity.upper()
            lines.append(f"  {tag:<8} {f.name:<{width}}  {f.message}")
        return "\n".join(lines)
