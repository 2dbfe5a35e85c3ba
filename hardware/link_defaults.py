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
#: how long before the end of a real-time step the hardware FMU takes its SAMPLE (s): it
#: must cover the SAMPLE's round trip and the controllers (docs/performance.md)
SAMPLE_LEAD = 0.004
#: how long after a real-time step's scheduled start the hardware FMU sends its SETPOINT
#: (s): on the rig's own schedule, so that each voltage acts for exactly one period however
#: late (up to this) the host starts the step; it must leave the SETPOINT's round trip before
#: the SAMPLE (docs/performance.md)
SEND_OFFSET = 0.0005
#: a step that starts this much earlier (s) than the rig's schedule moves the schedule (a
#: first step held up by one-off costs); less is the host's jitter, which leaves it
ANCHOR_SLACK = 0.001
#: device watchdog (s): the drives go off when set-points stop for this long
WATCHDOG = 0.1
#: reply timeout against a lockstep device (an unpaced run, --no-pace): such a device keeps
#: no wall-clock schedule, so a busy machine's stall of a few hundred ms is no fault; a dead
#: device is still found within a few seconds
LOCKSTEP_TIMEOUT = 1.0
#: device watchdog of such a run (s): above the reply timeout, so that the device has not
#: tripped when the PC retransmits a frame whose reply was lost or corrupted
LOCKSTEP_WATCHDOG = 3.0 * LOCKSTEP_TIMEOUT
#: the hardware FMU's parameters of an unpaced run against a lockstep device
LOCKSTEP = {"realtime": False, "timeout": LOCKSTEP_TIMEOUT, "watchdog": LOCKSTEP_WATCHDOG}
