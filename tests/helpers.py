"""Shared by the tests."""

#: Trials per compiled call in every Monte Carlo of the tests (`device_batch`): one
#: width, so a filter is compiled once per scenario length whatever the trial count,
#: and the numbers do not depend on how many trials a test asks for.
DEVICE_BATCH = 8
