"""Policies that are not learned here: the time-to-collision rule and its shield, and the reference policies."""
