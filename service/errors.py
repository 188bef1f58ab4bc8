"""Domain errors: what the service functions raise; problems.install maps each to its status."""

from __future__ import annotations


class DomainError(Exception):
    """An error the caller can act on; `detail` is the whole message."""

    def __init__(self, detail: str):
        super().__init__(detail)
        self.detail = detail


class NotFound(DomainError):
    """The resource does not exist (or belongs to another fleet: no leak)."""


class Conflict(DomainError):
    """The request is valid but the stored state refuses it."""


class Invalid(DomainError):
    """The input is unusable; `field` (a dotted path with indices) when one field is to blame."""

    def __init__(self, detail: str, *, field: str | None = None):
        super().__init__(f"{field}: {detail}" if field is not None else detail)
        self.field, self.message = field, detail


class Unavailable(DomainError):
    """A dependency (the model, the queue) cannot serve now; retrying later may help."""


def not_found(what: str) -> NotFound:
    """`what` not found."""
    return NotFound(f"{what} not found")


def invalid(field: str, message: str) -> Invalid:
    """`field`: `message`, naming the field."""
    return Invalid(message, field=field)
