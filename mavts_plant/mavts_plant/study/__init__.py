"""The offline study: closed-loop simulator, metrics and plots, the Monte-Carlo campaign and the baseline
comparison (``scripts/mavts sim|campaign|compare``, ``bench sim``)."""
