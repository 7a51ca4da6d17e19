"""Building-level control: virtual batteries, the tracking QP, parameter learning (Section III-C).

Nothing here imports :mod:`tclflex.sim`: a building controller sees only its own observations and the
aggregator's command, which is what lets it run on the building's own hardware.
"""
