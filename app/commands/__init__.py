"""Subcommands of ``bbt``, one module each (discovered by ``app.cli``)."""
