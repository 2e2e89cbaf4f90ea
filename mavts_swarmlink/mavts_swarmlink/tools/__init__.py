"""Command-line tools of Swarmlink: ``bench swarmlink`` and ``swarmlink decode``."""
