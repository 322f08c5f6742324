"""Detection: from per-frame scores to alarms and incidents, for every channel.

- ``triggers``: the CUSUM and k-of-n rules;
- ``tail``, ``alarm_rate``: calibrating a rule for false alarms per hour of nominal driving;
- ``sensor``: the sensor-health score from a monitor's curves;
- ``calibrate``: a monitor's whole ``detection`` section, and reading it back;
- ``channels``: one analysis's channels, each with its calibrated trigger;
- ``incidents``: the stretches where any channel fired.
"""
