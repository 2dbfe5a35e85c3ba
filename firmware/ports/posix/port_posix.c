/* The posix port: the firmware as a Linux process, for development and tests. The serial
 * line is a pseudo-terminal (the default; the slave's path is printed) or a TCP server on
 * 127.0.0.1 (socket://127.0.0.1:PORT printed); the gimbals are the simulated ones
 * (firmware/sim). The first line on standard output is the device path or URL, the log
 * goes to standard error.
 *
 *   gimbal-firmware [--listen pty|tcp] [--port N] [--initial-position AXIS=RAD]...
 *
 * What a microcontroller does in interrupts happens here in hal_idle(): it waits in ppoll()
 * for bytes or the next tick, hands each byte to fw_rx_isr() and calls fw_tick_isr() on the
 * tick's absolute schedule. SIGTERM and SIGINT stop it (drives off, counters printed,
 * exit 0); SIGUSR1 toggles the simulated e-stop input. Bad options: a message, exit 2. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "fw.h"
#include "hal.h"
#include "sim_gimbal.h"

#define EXIT_USAGE 2
/* a tick this late (ns) is skipped instead of run late: the process was suspended */
#define MAX_TICK_LAG_NS 1000000000LL

static int64_t boot_ns;
static int64_t period_ns, next_tick_ns;
static int listener = -1, client = -1, pty_master = -1, pty_slave = -1;
static int wake_pipe[2] = {-1, -1};
static volatile sig_atomic_t stop_requested, estop_toggles;

static int64_t monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* -- hal.h ---------------------------------------------------------------------------- */

void hal_init(void) {}

uint32_t hal_time_us(void) { return (uint32_t)((monotonic_ns() - boot_ns) / 1000); }

void hal_tick_start(uint32_t period_us)
{
    period_ns = (int64_t)period_us * 1000;
    next_tick_ns = monotonic_ns() + period_ns;
}

void hal_watchdog_kick(void) {}

void hal_log(const char *text, int32_t value)
{
    fprintf(stderr, "firmware: %.6f %s %ld\n", (monotonic_ns() - boot_ns) * 1e-9, text,
            (long)value);
}

static int link_fd(void) { return pty_master >= 0 ? pty_master : client; }

void hal_uart_write(const uint8_t *data, uint32_t n)
{
    int fd = link_fd();
    /* like a UART, the device sends whether anyone listens: what the link cannot take at
     * once is dropped */
    while (fd >= 0 && n > 0) {
        ssize_t written = pty_master >= 0 ? write(fd, data, n)
                                          : send(fd, data, n, MSG_NOSIGNAL | MSG_DONTWAIT);
        if (written <= 0) {
            if (written < 0 && errno == EINTR) continue;
            return;
        }
        data += written;
        n -= (uint32_t)written;
    }
}

static void drop_client(const char *why)
{
    close(client);
    client = -1;
    hal_log(why, 0);
}

static void accept_client(void)
{
    int fd = accept(listener, NULL, NULL);
    if (fd < 0) return;
    if (client >= 0) {   /* one PC at a time */
        close(fd);
        hal_log("link: refused a second PC", 0);
        return;
    }
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    fcntl(fd, F_SETFL, O_NONBLOCK);
    client = fd;
    hal_log("link: PC connected", 0);
}

static void receive(int fd)
{
    uint8_t buffer[4096];
    ssize_t n = read(fd, buffer, sizeof buffer);
    if (n == 0 && fd == client) drop_client("link: PC closed the connection");
    if (n < 0 && fd == client && errno != EAGAIN && errno != EINTR)
        drop_client("link: connection lost");
    for (ssize_t i = 0; i < n; i++) fw_rx_isr(buffer[i]);
}

static void run_due_ticks(void)
{
    int64_t now = monotonic_ns();
    if (now - next_tick_ns > MAX_TICK_LAG_NS)
        next_tick_ns += (now - next_tick_ns) / period_ns * period_ns;
    while (next_tick_ns <= now) {
        fw_tick_isr();
        next_tick_ns += period_ns;
    }
}

void hal_idle(void)
{
    struct pollfd fds[3];
    nfds_t n = 0;
    fds[n++] = (struct pollfd){.fd = wake_pipe[0], .events = POLLIN};
    if (listener >= 0) fds[n++] = (struct pollfd){.fd = listener, .events = POLLIN};
    if (link_fd() >= 0) fds[n++] = (struct pollfd){.fd = link_fd(), .events = POLLIN};
    int64_t wait = next_tick_ns - monotonic_ns();
    if (wait < 0) wait = 0;
    struct timespec timeout = {.tv_sec = wait / 1000000000LL, .tv_nsec = wait % 1000000000LL};
    if (ppoll(fds, n, &timeout, NULL) > 0) {
        for (nfds_t i = 0; i < n; i++) {
            if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
            if (fds[i].fd == wake_pipe[0]) {
                char drain[64];
                while (read(wake_pipe[0], drain, sizeof drain) > 0) {}
            } else if (fds[i].fd == listener) {
                accept_client();
            } else {
                receive(fds[i].fd);
            }
        }
    }
    if (estop_toggles) {
        estop_toggles = 0;
        sim_estop = !sim_estop;
        hal_log("e-stop input", sim_estop);
    }
    run_due_ticks();
}

/* -- the process ---------------------------------------------------------------------- */

static void on_signal(int signum)
{
    if (signum == SIGUSR1) estop_toggles = 1;
    else stop_requested = 1;
    int saved = errno;
    if (write(wake_pipe[1], "", 1) < 0) {}   /* a full pipe is awake already */
    errno = saved;
}

static int usage(const char *why)
{
    fprintf(stderr, "gimbal-firmware: error: %s\nusage: gimbal-firmware [--listen pty|tcp] "
            "[--port N] [--initial-position AXIS=RAD]...\n", why);
    return EXIT_USAGE;
}

static int open_pty(char *url, size_t size)
{
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) return -1;
    const char *name = ptsname(pty_master);
    if (!name) return -1;
    snprintf(url, size, "%s", name);
    /* this process holds the slave too, so that a PC closing it does not hang it up */
    pty_slave = open(name, O_RDWR | O_NOCTTY);
    if (pty_slave < 0) return -1;
    struct termios raw;
    tcgetattr(pty_slave, &raw);
    cfmakeraw(&raw);
    tcsetattr(pty_slave, TCSANOW, &raw);
    fcntl(pty_master, F_SETFL, O_NONBLOCK);
    return 0;
}

static int open_tcp(long port, char *url, size_t size)
{
    listener = socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    setsockopt(listener, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in address = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                                  .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    if (bind(listener, (struct sockaddr *)&address, sizeof address) || listen(listener, 1))
        return -1;
    socklen_t length = sizeof address;
    getsockname(listener, (struct sockaddr *)&address, &length);
    fcntl(listener, F_SETFL, O_NONBLOCK);
    snprintf(url, size, "socket://127.0.0.1:%u", ntohs(address.sin_port));
    return 0;
}

static int parse_position(const char *text, double initial[HAL_AXES])
{
    static const char *const names[HAL_AXES] = {"inner", "outer"};
    const char *eq = strchr(text, '=');
    for (int i = 0; eq && i < HAL_AXES; i++) {
        if ((size_t)(eq - text) != strlen(names[i]) || strncmp(text, names[i], eq - text))
            continue;
        char *end;
        double value = strtod(eq + 1, &end);
        if (end == eq + 1 || *end || !isfinite(value)) return -1;
        initial[i] = value;
        return 0;
    }
    return -1;
}

int main(int argc, char **argv)
{
    const char *listen_mode = "pty";
    long port = 0;
    int port_given = 0;
    double initial[HAL_AXES] = {NAN, NAN};
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--listen") && i + 1 < argc) {
            listen_mode = argv[++i];
            if (strcmp(listen_mode, "pty") && strcmp(listen_mode, "tcp"))
                return usage("--listen: expected pty or tcp");
        } else if (!strcmp(argv[i], "--port") && i + 1 < argc) {
            char *end;
            port = strtol(argv[++i], &end, 10);
            port_given = 1;
            if (*end || port < 0 || port > 65535)
                return usage("--port: expected a TCP port, 0 to 65535");
        } else if (!strcmp(argv[i], "--initial-position") && i + 1 < argc) {
            if (parse_position(argv[++i], initial))
                return usage("--initial-position: expected AXIS=RAD with AXIS inner or outer");
        } else {
            return usage("unknown option or missing value");
        }
    }
    if (port_given && strcmp(listen_mode, "tcp"))
        return usage("--port applies to --listen tcp only");

    boot_ns = monotonic_ns();
    const char *why = "";
    if (sim_init(initial, hal_time_us(), &why)) {
        fprintf(stderr, "gimbal-firmware: error: --initial-position: %s\n", why);
        return EXIT_USAGE;
    }
    char url[128];
    int failed = !strcmp(listen_mode, "tcp") ? open_tcp(port, url, sizeof url)
                                             : open_pty(url, sizeof url);
    if (failed) {
        if (!strcmp(listen_mode, "tcp"))
            fprintf(stderr, "gimbal-firmware: error: cannot listen on 127.0.0.1:%ld (%s)\n",
                    port, strerror(errno));
        else
            fprintf(stderr, "gimbal-firmware: error: cannot open a pseudo-terminal (%s)\n",
                    strerror(errno));
        return EXIT_USAGE;
    }
    if (pipe(wake_pipe)) return 1;
    fcntl(wake_pipe[0], F_SETFL, O_NONBLOCK);
    fcntl(wake_pipe[1], F_SETFL, O_NONBLOCK);
    struct sigaction action = {.sa_handler = on_signal};
    sigemptyset(&action.sa_mask);
    sigaction(SIGTERM, &action, NULL);
    sigaction(SIGINT, &action, NULL);
    sigaction(SIGUSR1, &action, NULL);
    signal(SIGPIPE, SIG_IGN);

    printf("%s\n", url);
    fflush(stdout);
    fw_boot();
    while (!stop_requested) {
        fw_poll();
        if (!fw_work_pending() && !stop_requested) hal_idle();
    }
    hal_drive_enable(false);
    const FwStats *s = fw_stats();
    fprintf(stderr, "firmware: stopped: %lu frames received, %lu bad, %lu sent, "
            "%lu retransmissions, %lu set-points, %lu ticks (%lu skipped), %lu bytes lost\n",
            (unsigned long)s->frames_received, (unsigned long)s->bad_frames,
            (unsigned long)s->frames_sent, (unsigned long)s->retransmissions,
            (unsigned long)s->setpoints, (unsigned long)s->ticks,
            (unsigned long)s->ticks_skipped, (unsigned long)s->rx_overflows);
    return 0;
}
