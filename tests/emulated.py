"""Settings shared by the tests that drive the emulated board (real firmware under simavr, run
in real time behind a pty) through SerialBackend.

``PACED``: the board options of the tests whose subject is not the PC's own timing: the board
waits for a PC that left its bytes unread for more than ``HOST_LEAD`` (10 ms of emulated time;
``EmulatedBoard(host_lead=...)``), so a test process descheduled by a loaded machine cannot trip
its link watchdog. A PC that keeps reading sees the board exactly as at real time, and every
check is in firmware time, so nothing they test changes. The tests of what the board does when
the PC goes quiet (the watchdog tripping after a PC stall, in tests/test_serial_backend.py) and
of the Uno-like reset on open run it at plain real time.

``TOLERANT``: the link settings of the tests that are not about the link's timeouts, the
longest watchdog the board takes (0.5 s) and a 2 s telemetry timeout (the PC's clock: an
emulator descheduled for longer than the default 0.5 s sends nothing meanwhile). Before
``PACED``, two copies of tests/test_serial_backend.py at once failed 3-4 tests a run with "the
board's link watchdog tripped" with the defaults (0.1 s, 0.5 s), and two copies of
tests/test_firmware_encoders.py at load 10-13 tripped even the 0.5 s watchdog; the watchdog and
link-drop tests set their own.
"""

from falcon_twin.backends.emulator import HOST_LEAD

PACED = {"host_lead": HOST_LEAD}
TOLERANT = {"watchdog": 0.5, "link_timeout": 2.0}
