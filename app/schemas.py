"""Form input as Pydantic models: what each HTML form may carry, parsed and checked.

Every field arrives as a string (or not at all). A bad field raises ``FormError`` carrying one
sentence for the page, the first problem in field order; checks that need the database (a
code already in use) stay in the services.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Mapping
from typing import Annotated, Any, ClassVar, Self

from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError, model_validator
from pydantic_core import PydanticCustomError

SEXES = ("female", "male", "other")
HANDS = ("left", "right")
ROLES = ("therapist", "admin")
MAX_ID = 2**31 - 1  # the INTEGER columns' range


class FormError(ValueError):
    """A form refused; the message is shown on the page."""


def _refuse(message: str) -> PydanticCustomError:
    return PydanticCustomError("form", message)


def _text(value: Any) -> str:
    return "" if value is None else str(value)


def optional_int(label: str, lo: int, hi: int | Callable[[], int]) -> BeforeValidator:
    """Blank -> None, else a whole number in [lo, hi] (``hi`` may be computed per request)."""

    def parse(value: Any) -> int | None:
        raw = _text(value).strip()
        if not raw:
            return None
        try:
            n = int(raw)
        except ValueError:
            raise _refuse(f"{label} must be a whole number.") from None
        top = hi() if callable(hi) else hi
        if not lo <= n <= top:
            raise _refuse(f"{label} must be between {lo} and {top}.")
        return n

    return BeforeValidator(parse)


def optional_choice(label: str, choices: tuple[str, ...]) -> BeforeValidator:
    """Blank -> None, else one of ``choices`` exactly."""

    def parse(value: Any) -> str | None:
        if not value:
            return None
        if value not in choices:
            raise _refuse(f"{label} must be one of: {', '.join(choices)}.")
        return str(value)

    return BeforeValidator(parse)


def required_code(message: str) -> BeforeValidator:
    """A required pseudonymous code, stripped, at most 64 characters."""

    def parse(value: Any) -> str:
        raw = _text(value).strip()
        if not raw or len(raw) > 64:
            raise _refuse(message)
        return raw

    return BeforeValidator(parse)


def optional_text(limit: int | None = None) -> BeforeValidator:
    """Stripped (and cut to ``limit`` characters); blank -> None."""
    return BeforeValidator(lambda value: _text(value).strip()[:limit] or None)


def _visit_date(value: Any) -> dt.date:
    try:
        return dt.date.fromisoformat(_text(value).strip())
    except ValueError:
        raise _refuse("Enter the visit date as YYYY-MM-DD.") from None


def _this_year() -> int:
    return dt.date.today().year


class Form(BaseModel):
    """Parsed from a form's string fields; unknown fields (``csrf_token``) are ignored."""

    model_config = ConfigDict(frozen=True)
    repeated: ClassVar[tuple[str, ...]] = ()  # fields sent once per ticked box

    @classmethod
    def parse(cls, form: Mapping[str, Any]) -> Self:
        """From a form: the last value of a field sent twice (as Starlette's ``get``); a field
        without a default that the form leaves out is read as blank."""
        data: dict[str, Any] = {k: v for k, v in form.items() if isinstance(v, str)}
        getlist = getattr(form, "getlist", None)
        for name in cls.repeated:
            data[name] = getlist(name) if getlist else data.get(name, [])
        for name, field in cls.model_fields.items():
            if field.is_required():
                data.setdefault(name, "")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise FormError(exc.errors()[0]["msg"]) from None


Sex = Annotated[str | None, optional_choice("Sex", SEXES)]
DominantHand = Annotated[str | None, optional_choice("Dominant hand", HANDS)]
Notes = Annotated[str | None, optional_text()]


class PatientForm(Form):
    code: Annotated[
        str, required_code("The pseudonymous code is required (at most 64 characters).")
    ]
    birth_year: Annotated[int | None, optional_int("Birth year", 1900, _this_year)]
    sex: Sex
    dominant_hand: DominantHand
    affected_side: Annotated[str | None, optional_choice("Affected side", HANDS)]
    diagnosis: Annotated[str | None, optional_text(200)]
    notes: Notes


class VisitForm(Form):
    date: Annotated[dt.date, BeforeValidator(_visit_date)]
    fma_ue: Annotated[int | None, optional_int("FMA-UE", 0, 66)]
    notes: Notes


class HealthySubjectForm(Form):
    code: Annotated[str, required_code("The subject code is required (at most 64 characters).")]
    age: Annotated[int | None, optional_int("Age", 1, 120)]
    sex: Sex
    dominant_hand: DominantHand
    notes: Notes


class UserForm(Form):
    """A new user; e-mail, role and password rules are ``users.create_user``'s (the CLI's too)."""

    email: str = ""
    role: str = "therapist"
    password: Annotated[str | None, BeforeValidator(lambda v: v or None)]  # blank: generate one


class UserActiveForm(Form):
    active: Annotated[bool, BeforeValidator(lambda v: v == "1")]


def _role(value: Any) -> str:
    if value not in ROLES:
        raise _refuse(f"Role must be one of: {', '.join(ROLES)}.")
    return str(value)


class UserRoleForm(Form):
    role: Annotated[str, BeforeValidator(_role)]


class PasswordChangeForm(Form):
    """The user's own change; the policy is ``users``' (``app/passwords.py``)."""

    current_password: str = ""
    new_password: str = ""
    confirm_password: str = ""

    @model_validator(mode="after")
    def _confirmed(self) -> Self:
        if not self.new_password:
            raise _refuse("Enter a new password.")
        if self.new_password != self.confirm_password:
            raise _refuse("The two new passwords differ.")
        return self


def _ids(values: Any) -> list[int]:
    digits = [v for v in values if isinstance(v, str) and v.isascii() and v.isdigit()]
    return [int(v) for v in digits if len(v) <= 10 and 0 < int(v) <= MAX_ID]


class ReferenceBuildForm(Form):
    """The healthy recordings ticked on the references page (non-numbers are ignored)."""

    repeated = ("recording_id",)
    recording_id: Annotated[list[int], BeforeValidator(_ids)] = []
