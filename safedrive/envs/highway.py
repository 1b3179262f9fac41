"""The safety signals every backend yields: ``collision`` and ``deviation`` (boolean, per step), ``speed``
(m/s) and ``lateral_offset`` (m from the centre of the ego's lane).

What counts as a deviation is ``env.deviation``: ``road``, the ego leaves the road; ``lateral``, the ego
is more than ``env.max_lateral_offset`` metres from its lane's centre line.
"""

DEVIATION_MODES = ("road", "lateral")
