"""The password policy: at least 10 characters, and not guessable.

"Guessable" is zxcvbn's judgement (the Python port of Dropbox's estimator, offline: it ships
frequency lists of 30,000 common passwords, English words, names and surnames, and scores
keyboard walks, dates, repeats and l33t substitutions): a score under 3 of 4 is refused. The
user's e-mail and the app's name count as known words.
"""

from __future__ import annotations

from zxcvbn import zxcvbn

MIN_LENGTH = 10
MAX_LENGTH = 256
MIN_SCORE = 3
_SCORED_CHARS = 100  # zxcvbn's time grows with length; past this a password is not weak anyway


class PasswordPolicyError(ValueError):
    """The message says what is wrong, for the form."""


def check(password: str, *, email: str = "") -> None:
    """Raise ``PasswordPolicyError`` unless ``password`` is acceptable for ``email``'s account."""
    if len(password) < MIN_LENGTH:
        raise PasswordPolicyError(f"The password must have at least {MIN_LENGTH} characters.")
    if len(password) > MAX_LENGTH:
        raise PasswordPolicyError(f"The password must have at most {MAX_LENGTH} characters.")
    known = ["bbt", "vision", "bbtvision", "clinic", "admin", "therapist"]
    if email:
        local, _, domain = email.lower().partition("@")
        known += [email.lower(), local, *domain.split(".")]
    result = zxcvbn(password[:_SCORED_CHARS], user_inputs=[k for k in known if k])
    if result["score"] < MIN_SCORE:
        hint = result.get("feedback", {}).get("warning") or "it is too easy to guess"
        raise PasswordPolicyError(
            f"Choose a stronger password: {hint.rstrip('.')}. A few unrelated words work well."
        )
