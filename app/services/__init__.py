"""Service functions: keyword-only, the session first; the caller commits."""
