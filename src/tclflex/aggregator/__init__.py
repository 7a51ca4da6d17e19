"""The central load aggregator (Section III-A): a learnable filter over the predicted aggregate demand,
apportioned to the buildings, trained online by a natural evolution strategy.

The aggregator sees only the buildings' forecasts, their no-storage loads of the past hours and a scalar daily
return; it never imports the simulator.
"""
