"""Test helpers shared by the suite: project paths and environments (``project``), helper processes."""
