"""Settings shared by the tests that drive the emulated board (real firmware under simavr, run
in real time behind a pty) through SerialBackend.

``TOLERANT``: the link settings of the tests that are not about the link's timeouts, the
longest watchdog the board takes (0.5 s) and a 2 s telemetry timeout. The board runs in real
time and the defaults (0.1 s, 0.5 s) tripped when a loaded 2-core machine descheduled the test
process for longer (two copies of tests/test_serial_backend.py at once failed 3-4 tests a run
with "the board's link watchdog tripped"); the watchdog and link-drop tests set their own.
"""

TOLERANT = {"watchdog": 0.5, "link_timeout": 2.0}
