"""Subcommands of the ``deltaservo`` CLI, one module each (see :mod:`deltaservo.sim.cli`)."""
