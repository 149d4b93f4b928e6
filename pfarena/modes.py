"""Robot modes: the names and integer codes shared by the simulation, metrics and renderers.

``Snapshot.modes`` holds these codes (int8); ``MODES[code]`` is the name written to traces.
``queued``: waiting at a full charger's queue (its target is still the charger).
"""

MODES = ("to_goal", "to_home", "to_charger", "charging", "depleted", "stalled", "queued")
TO_GOAL, TO_HOME, TO_CHARGER, CHARGING, DEPLETED, STALLED, QUEUED = range(len(MODES))
