"""Command lines: ``vibsep-ros`` and the ``vibsep monitor``/``diagnose``/``bag`` subcommands."""
