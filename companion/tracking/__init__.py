"""The tracker's parts: the mode machine, the detection intake, the control step, the gimbal
and the step's report; companion.tracker composes them."""
