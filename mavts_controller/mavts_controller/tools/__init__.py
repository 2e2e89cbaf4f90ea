"""Command-line tools of the control core: ``bench mpc`` and the model report (``scripts/mavts model``)."""
