"""The safety supervisor: pure decisions on (state, inputs, time), the last stage before the
vehicle."""
