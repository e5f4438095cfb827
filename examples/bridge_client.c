/* A device loop at 1 kHz against `vishard7-qp serve` (protocol: docs/bridge.md).
 *
 *   cc -O2 -Wall examples/bridge_client.c -lm -o bridge_client
 *   ./bridge_client [--host 127.0.0.1] [--port 30200] [--seconds 10] [--wait spin|poll]
 *
 * Every period (absolute clock_nanosleep deadlines on CLOCK_MONOTONIC) it sends the
 * posture q and a commanded twist (a slow sideways sway with a yaw), waits for the reply
 * until 0.8 ms into the period, and integrates q <- q + dt qdot as the device would.
 * --wait spin (default): it polls the socket without sleeping while it waits for the
 * reply, for at most --spin-us (300) microseconds, then sleeps in poll() (this core busy
 * for the round trip, ~0.1 ms of each period: a sleeping process's wake-up costs tens
 * of microseconds, and more in the tail; the bound leaves the core to the system when a
 * reply is late); --wait poll: it sleeps in poll() until the reply comes. The
 * watchdog: no reply in time -> this period holds the last safe command, zero velocity
 * (a haptic device must never keep an old velocity), and counts a miss. At the end it
 * prints the round trip (p50, p99, p99.9, max) and the deadline misses.
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netdb.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define NQ 7
#define NT 6
#define REQUEST_SIZE 164
#define REPLY_SIZE 112
#define PERIOD_NS 1000000L
#define WAIT_NS 800000L       /* reply deadline within the period */
#define MISS_US 500.0         /* a round trip longer than this counts as a deadline miss */

enum { F_RESET = 1 };
enum { R_DAMPED = 1, R_RELAXED = 2, R_FALLBACK = 4, R_ERROR = 8 };

static void put_u16(uint8_t *p, uint16_t v) { p[0] = v & 0xff; p[1] = v >> 8; }
static void put_u32(uint8_t *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = (v >> (8 * i)) & 0xff; }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
/* IEEE 754 doubles, little-endian on the wire */
static void put_f64(uint8_t *p, double d) { uint64_t v; memcpy(&v, &d, 8); for (int i = 0; i < 8; i++) p[i] = (v >> (8 * i)) & 0xff; }
static double get_f64(const uint8_t *p) {
    uint64_t v = 0; for (int i = 0; i < 8; i++) v |= (uint64_t)p[i] << (8 * i);
    double d; memcpy(&d, &v, 8); return d;
}

static double now_us(void) {
    struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e6 + t.tv_nsec * 1e-3;
}
static void add_ns(struct timespec *t, long ns) {
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) { t->tv_nsec -= 1000000000L; t->tv_sec++; }
}
static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y);
}
static double pct(const double *s, long n, double p) {
    if (n == 0) return NAN;
    long k = (long)ceil(p / 100.0 * n) - 1; if (k < 0) k = 0; if (k >= n) k = n - 1;
    return s[k];
}

int main(int argc, char **argv) {
    const char *host = "127.0.0.1";
    int port = 30200;
    double seconds = 10.0;
    int spin = 1;
    double spin_us = 300.0;  /* --spin-us: how long --wait spin busy-waits before it sleeps */
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--host") && i + 1 < argc) host = argv[++i];
        else if (!strcmp(argv[i], "--port") && i + 1 < argc) port = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
        else if (!strcmp(argv[i], "--wait") && i + 1 < argc && !strcmp(argv[i + 1], "spin")) { spin = 1; i++; }
        else if (!strcmp(argv[i], "--wait") && i + 1 < argc && !strcmp(argv[i + 1], "poll")) { spin = 0; i++; }
        else if (!strcmp(argv[i], "--spin-us") && i + 1 < argc) spin_us = atof(argv[++i]);
        else {
            fprintf(stderr, "usage: %s [--host H] [--port P] [--seconds S] [--wait spin|poll] [--spin-us US]\n",
                    argv[0]);
            return 2;
        }
    }
    if (port <= 0 || port > 65535 || !(seconds > 0.0) || !(spin_us >= 0.0)) {
        fprintf(stderr, "bad --port, --seconds or --spin-us\n");
        return 2;
    }
    uint16_t probe = 1;
    if (*(uint8_t *)&probe != 1) { fprintf(stderr, "this example assumes a little-endian host\n"); return 2; }

    struct addrinfo hints = {0}, *ai;
    hints.ai_family = AF_UNSPEC; hints.ai_socktype = SOCK_DGRAM;
    char portstr[16]; snprintf(portstr, sizeof portstr, "%d", port);
    if (getaddrinfo(host, portstr, &hints, &ai) != 0) { fprintf(stderr, "cannot resolve %s\n", host); return 2; }
    int fd = socket(ai->ai_family, SOCK_DGRAM, 0);
    if (fd < 0 || connect(fd, ai->ai_addr, ai->ai_addrlen) < 0) { perror("socket"); return 2; }
    freeaddrinfo(ai);

    /* the handle at (0.30, 0) m, heading -pi/2, q6 = pi/2 */
    double q[NQ] = {0, -0.047062732084234837, 1.7600879975173331, 2.9993637149515915, 0, 1.5707963267948966, 0};
    const double dt = 1e-3;
    long ticks = (long)(seconds * 1000.0 + 0.5);
    double *rtt = malloc(sizeof(double) * (ticks > 0 ? ticks : 1));
    long replies = 0, misses = 0, late = 0, errors = 0, damped = 0, relaxed = 0, fallback = 0;
    uint8_t req[REQUEST_SIZE], rep[REPLY_SIZE + 1];
    struct timespec next; clock_gettime(CLOCK_MONOTONIC, &next);

    for (long k = 0; k < ticks; k++) {
        add_ns(&next, PERIOD_NS);
        double t = k * dt;
        double twist[NT] = {0.0, 0.05 * sin(2 * M_PI * 0.5 * t), 0.0, 0.0, 0.0, 0.3 * sin(2 * M_PI * 0.25 * t)};
        uint32_t seq = (uint32_t)(k + 1);
        memset(req, 0, sizeof req);
        memcpy(req, "V7QP", 4); put_u16(req + 4, 1); put_u16(req + 6, k == 0 ? F_RESET : 0); put_u32(req + 8, seq);
        for (int i = 0; i < NQ; i++) put_f64(req + 12 + 8 * i, q[i]);
        for (int i = 0; i < NT; i++) put_f64(req + 68 + 8 * i, twist[i]);
        double t0 = now_us();
        if (send(fd, req, sizeof req, 0) != (ssize_t)sizeof req) { errors++; }
        double qdot[NQ] = {0};   /* watchdog default: hold, zero velocity */
        int got = 0;
        while (!got) {
            double left_us = WAIT_NS * 1e-3 - (now_us() - t0);
            if (left_us <= 0) break;
            ssize_t n;
            if (spin && now_us() - t0 < spin_us) {  /* busy-wait: no wake-up between the reply and us */
                n = recv(fd, rep, sizeof rep, MSG_DONTWAIT);
                if (n < 0) continue;  /* EAGAIN: nothing yet (the loop re-checks the deadline) */
            } else {  /* sleep until the reply (or, spinning, after spin_us: leave the core to others) */
                struct pollfd pfd = {fd, POLLIN, 0};
                int r = poll(&pfd, 1, (int)ceil(left_us / 1000.0));
                if (r <= 0) { if (r < 0 && errno == EINTR) continue; break; }
                n = recv(fd, rep, sizeof rep, 0);
            }
            if (n != REPLY_SIZE || memcmp(rep, "V7QP", 4) || get_u32(rep + 8) != seq) continue;  /* stale */
            double us = now_us() - t0;
            uint16_t flags = get_u16(rep + 6);
            if (flags & R_ERROR) { errors++; got = 1; break; }
            for (int i = 0; i < NQ; i++) qdot[i] = get_f64(rep + 16 + 8 * i);
            if (flags & R_DAMPED) damped++;
            if (flags & R_RELAXED) relaxed++;
            if (flags & R_FALLBACK) fallback++;
            rtt[replies++] = us;
            if (us > MISS_US) late++;
            got = 1;
        }
        if (!got) misses++;
        for (int i = 0; i < NQ; i++) q[i] += dt * qdot[i];
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) == EINTR) {}
    }
    qsort(rtt, replies, sizeof(double), cmp);
    if (spin) printf("wait for the reply: spin (up to %.0f us, then poll)\n", spin_us);
    else printf("wait for the reply: poll\n");
    printf("ticks %ld replies %ld errors %ld (damped %ld relaxed %ld fallback %ld)\n", ticks, replies, errors,
           damped, relaxed, fallback);
    printf("round trip [us]: p50 %.1f p99 %.1f p99.9 %.1f max %.1f\n", pct(rtt, replies, 50), pct(rtt, replies, 99),
           pct(rtt, replies, 99.9), replies ? rtt[replies - 1] : NAN);
    printf("deadline misses: %ld without a reply in %.1f ms (watchdog held zero velocity), %ld over %.0f us\n",
           misses, WAIT_NS * 1e-6, late, MISS_US);
    printf("q at the end: ");
    for (int i = 0; i < NQ; i++) printf("%.4f ", q[i]);
    printf("\n");
    free(rtt);
    close(fd);
    return errors ? 1 : 0;
}
