"""The serial link's and the device's defaults, written once (docs/protocol.md).

Everything that needs one of these (the link, the hardware FMU's parameters, the virtual
gimbal's configuration, the command-line help) imports it from here.
"""

#: line speed (baud); docs/protocol.md gives the wire time per exchange
BAUDRATE = 1_000_000
#: seconds to wait for a reply before retransmitting (then failing)
TIMEOUT = 0.05
#: retransmissions of an unanswered frame (same sequence number) before failing
RETRIES = 1
#: CRC or framing errors tolerated in one session; more is a failure
MAX_BAD_FRAMES = 10
#: control period (s): one SETPOINT per period, the scenario's communication step
PERIOD = 0.01
#: device watchdog (s): the drives go off when set-points stop for this long
WATCHDOG = 0.1
