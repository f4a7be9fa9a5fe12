"""One module per ``poseforge`` subcommand (see :mod:`pipeline.cli`)."""
