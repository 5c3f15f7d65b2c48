"""The ``qfb`` command and its subcommands: run, experiment, arms, pose, sweep, live."""
