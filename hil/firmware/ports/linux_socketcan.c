/* mptsc-bench-c: the C bench on Linux SocketCAN with the sim plant (linear model).
 *
 *   mptsc-bench-c --channel vcan0 [--base-id 0x100] [--realtime] [--boot-counter N]
 *                 [--seed N] [--duration S] [--xcp-can | --xcp-udp HOST:PORT] [--xcp-lease-ms MS]
 *
 * --xcp-can: an XCP slave (xcp.h) as well, on the same channel, on the generated ids
 * BCFG_XCP_CAN_MASTER_ID / BCFG_XCP_CAN_SLAVE_ID; --xcp-udp HOST:PORT: XCP on UDP, with or
 * without --channel (without: XCP alone, no CAN interface needed).
 *
 * Same words as `mptsc bench serve`. --realtime: a periodic 10 kHz loop on CLOCK_MONOTONIC
 * (clock_nanosleep TIMER_ABSTIME) under SCHED_FIFO where permitted; otherwise experiments run
 * as fast as possible. A real bench replaces the sim plant by its valve I/O (see README.md).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include "bench.h"
#include "sim_plant.h"
#include "xcp.h"
#include "xcp_linux_udp.h"

typedef struct port {
    sim_plant_t plant; /* first: the plant functions take the HAL ctx as sim_plant_t * */
    int fd;
} port_t;

static volatile sig_atomic_t g_stop = 0;
static bench_t g_bench; /* the one bench_t */
static xcp_t g_xcp;     /* the XCP slave beside it (--xcp-can / --xcp-udp) */

static void on_signal(int sig) { (void)sig; g_stop = 1; }

static uint64_t clock_us(void *ctx)
{
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static int can_send(void *ctx, const bench_frame_t *f)
{
    port_t *p = (port_t *)ctx;
    struct can_frame cf;
    int tries;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id & CAN_SFF_MASK;
    cf.can_dlc = f->len;
    memcpy(cf.data, f->data, f->len);
    for (tries = 0; tries < 20; ++tries) {
        ssize_t n = write(p->fd, &cf, sizeof cf);
        if (n == (ssize_t)sizeof cf) return 0;
        if (n < 0 && (errno == ENOBUFS || errno == EAGAIN || errno == EINTR)) {
            struct pollfd pf = {p->fd, POLLOUT, 0};
            poll(&pf, 1, 1); /* TX queue full: wait and retry, do not drop */
            continue;
        }
        return -1;
    }
    return -1;
}

/* the arrival of a received frame on clock_us, from its kernel receive timestamp
 * (SO_TIMESTAMPNS, CLOCK_REALTIME): now - age; 0 (unknown) if the age is not plausible */
static uint64_t arrival_us(const struct timespec *rx)
{
    struct timespec real;
    int64_t age_us;
    uint64_t now = clock_us(NULL);
    clock_gettime(CLOCK_REALTIME, &real);
    age_us = ((int64_t)real.tv_sec - (int64_t)rx->tv_sec) * 1000000 + ((int64_t)real.tv_nsec - (int64_t)rx->tv_nsec) / 1000;
    if (age_us < 0 || age_us > 5000000 || (uint64_t)age_us >= now) return 0; /* clock stepped */
    return now - (uint64_t)age_us;
}

static int can_recv(void *ctx, bench_frame_t *f)
{
    port_t *p = (port_t *)ctx;
    struct can_frame cf;
    struct iovec iov = {&cf, sizeof cf};
    char ctrl[CMSG_SPACE(sizeof(struct timespec))];
    struct msghdr mh;
    struct cmsghdr *c;
    ssize_t n;
    memset(&mh, 0, sizeof mh);
    mh.msg_iov = &iov;
    mh.msg_iovlen = 1;
    mh.msg_control = ctrl;
    mh.msg_controllen = sizeof ctrl;
    n = recvmsg(p->fd, &mh, MSG_DONTWAIT);
    if (n != (ssize_t)sizeof cf) return 0;
    memset(f, 0, sizeof *f);
    for (c = CMSG_FIRSTHDR(&mh); c != NULL; c = CMSG_NXTHDR(&mh, c))
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(c), sizeof ts);
            f->t_us = arrival_us(&ts);
        }
    f->flags = (uint8_t)(((cf.can_id & CAN_EFF_FLAG) ? BENCH_FRAME_EXT : 0) | ((cf.can_id & CAN_RTR_FLAG) ? BENCH_FRAME_RTR : 0)
                         | ((cf.can_id & CAN_ERR_FLAG) ? BENCH_FRAME_ERR : 0));
    f->id = cf.can_id & ((cf.can_id & CAN_EFF_FLAG) ? CAN_EFF_MASK : CAN_SFF_MASK);
    f->len = cf.can_dlc > 8 ? 8 : cf.can_dlc;
    memcpy(f->data, cf.data, f->len);
    return 1;
}

static int no_can_send(void *ctx, const bench_frame_t *f) { (void)ctx; (void)f; return 0; }
static int no_can_recv(void *ctx, bench_frame_t *f) { (void)ctx; (void)f; return 0; }

static int open_can(const char *channel)
{
    struct sockaddr_can addr;
    struct ifreq ifr;
    int on = 1;
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) { perror("socket(PF_CAN)"); return -1; }
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, channel, IFNAMSIZ - 1);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) { fprintf(stderr, "error: no CAN interface %s: %s\n", channel, strerror(errno)); close(fd); return -1; }
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("bind"); close(fd); return -1; }
    /* kernel receive timestamps: the bench judges the host's lease by a frame's arrival */
    if (setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0)
        fprintf(stderr, "warning: no receive timestamps (SO_TIMESTAMPNS: %s): the lease is judged when a frame is processed\n", strerror(errno));
    return fd;
}

static void usage(void)
{
    fprintf(stderr, "usage: mptsc-bench-c [--channel CH] [--base-id N] [--realtime] [--boot-counter N] [--seed N] [--duration S]\n"
                    "                     [--xcp-can | --xcp-udp HOST:PORT] [--xcp-lease-ms MS]   (--channel or --xcp-udp)\n");
}

int main(int argc, char **argv)
{
    const char *channel = NULL;
    long base_id = BCFG_BASE_ID, boot = 1;
    unsigned long long seed = 1;
    double duration = -1.0;
    int realtime = 0, i, xcp_can = 0;
    const char *xcp_udp = NULL;
    long xcp_lease_ms = 1000;
    xcp_udp_port_t udp;
    port_t port;
    bench_hal_t hal;
    uint64_t t_end = 0;
    struct timespec next;
    for (i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--realtime")) { realtime = 1; continue; }
        if (!strcmp(a, "--xcp-can")) { xcp_can = 1; continue; }
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) { usage(); return 0; }
        if (v == NULL) { usage(); return 2; }
        if (!strcmp(a, "--channel") || !strcmp(a, "-c")) channel = v;
        else if (!strcmp(a, "--base-id")) base_id = strtol(v, NULL, 0);
        else if (!strcmp(a, "--boot-counter")) boot = strtol(v, NULL, 0);
        else if (!strcmp(a, "--seed")) seed = strtoull(v, NULL, 0);
        else if (!strcmp(a, "--duration")) duration = strtod(v, NULL);
        else if (!strcmp(a, "--xcp-udp")) xcp_udp = v;
        else if (!strcmp(a, "--xcp-lease-ms")) xcp_lease_ms = strtol(v, NULL, 0);
        else { usage(); return 2; }
        ++i;
    }
    if (channel == NULL && xcp_udp == NULL) { usage(); return 2; }
    if (xcp_can && (channel == NULL || xcp_udp != NULL)) {
        fprintf(stderr, "error: --xcp-can runs XCP on --channel's bus (and not with --xcp-udp)\n");
        return 2;
    }
    if (xcp_lease_ms < 100 || xcp_lease_ms > 60000) { fprintf(stderr, "error: --xcp-lease-ms must be in 100..60000\n"); return 2; }
    if (base_id < 0 || base_id % 0x20 || base_id > 0x7E0) {
        fprintf(stderr, "error: --base-id must be a multiple of 0x20 in 0..0x7E0, got 0x%lX\n", base_id);
        return 2;
    }
    if (boot < 0 || boot > 0xFFFF) { fprintf(stderr, "error: --boot-counter must be in 0..65535\n"); return 2; }
    memset(&port, 0, sizeof port);
    if (sim_plant_init(&port.plant, bench_cfg.sim_noise_std, seed) != 0) { fprintf(stderr, "error: cannot discretise the model\n"); return 1; }
    port.fd = -1;
    if (channel != NULL) {
        port.fd = open_can(channel);
        if (port.fd < 0) return 1;
    }
    memset(&hal, 0, sizeof hal);
    sim_plant_hal(&hal, &port.plant);
    hal.ctx = &port;
    hal.clock_us = clock_us;
    hal.can_send = channel != NULL ? can_send : no_can_send;
    hal.can_recv = channel != NULL ? can_recv : no_can_recv;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    if (realtime) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = 80;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
            fprintf(stderr, "warning: SCHED_FIFO not permitted (%s); running at normal priority\n", strerror(errno));
        if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
            fprintf(stderr, "warning: mlockall failed (%s)\n", strerror(errno));
    }
    bench_init(&g_bench, &hal, (uint16_t)base_id, (uint16_t)boot);
    udp.fd = -1;
    if (xcp_can || xcp_udp != NULL) {
        xcp_init(&g_xcp, &g_bench, xcp_can ? XCP_TL_CAN : XCP_TL_UDP, (uint64_t)xcp_lease_ms * 1000u);
        if (xcp_can && xcp_attach_can(&g_xcp, BCFG_XCP_CAN_MASTER_ID, BCFG_XCP_CAN_SLAVE_ID) != 0) {
            fprintf(stderr, "error: the XCP ids 0x%03X / 0x%03X overlap the bench's window 0x%03lX..0x%03lX\n",
                    (unsigned)BCFG_XCP_CAN_MASTER_ID, (unsigned)BCFG_XCP_CAN_SLAVE_ID, base_id, base_id + 0x1F);
            return 2;
        }
        if (xcp_udp != NULL && xcp_udp_open(&udp, &g_xcp, xcp_udp) != 0) return 1;
        printf("XCP slave on %s%s: EPK %.*s, lease %ld ms\n", xcp_can ? "CAN ids " : "UDP ", xcp_can ? "" : xcp_udp,
               (int)g_xcp.epk_len, g_xcp.epk, xcp_lease_ms);
        if (xcp_can) printf("XCP CAN ids: master 0x%03X, slave 0x%03X\n", (unsigned)BCFG_XCP_CAN_MASTER_ID, (unsigned)BCFG_XCP_CAN_SLAVE_ID);
    }
    printf("bench serving on socketcan channel '%s': base id 0x%03lX, config hash 0x%08X, DBC hash 0x%08X, "
           "boot counter %ld, %s (C bench, sim plant, step in %s)\n",
           channel != NULL ? channel : "(none)", base_id, (unsigned)bench_cfg.config_hash, (unsigned)bench_cfg.dbc_hash, boot,
           realtime ? "realtime" : "as fast as possible", sizeof(mptsc_real_t) == 4 ? "float32" : "double");
    fflush(stdout);
    if (duration >= 0) t_end = clock_us(NULL) + (uint64_t)(duration * 1e6);
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!g_stop && (duration < 0 || clock_us(NULL) < t_end)) {
        const int xcp_on = xcp_can || xcp_udp != NULL;
        if (port.fd >= 0) bench_poll(&g_bench);
        if (udp.fd >= 0) xcp_udp_pump(&udp, &g_xcp, 16);
        if (xcp_on) xcp_poll(&g_xcp);
        if (bench_running(&g_bench) || (xcp_on && xcp_running(&g_xcp))) {
            if (bench_running(&g_bench)) bench_sample(&g_bench);
            else xcp_sample(&g_xcp);
            if (realtime) {
                next.tv_nsec += BENCH_SAMPLE_US * 1000;
                if (next.tv_nsec >= 1000000000L) { next.tv_nsec -= 1000000000L; next.tv_sec++; }
                while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) == EINTR && !g_stop) {}
            }
            continue;
        }
        clock_gettime(CLOCK_MONOTONIC, &next); /* the next run's sample clock starts from now */
        {
            struct pollfd pf[2] = {{port.fd, (short)(POLLIN | (bench_tx_pending(&g_bench) ? POLLOUT : 0)), 0},
                                   {udp.fd, POLLIN, 0}};
            poll(pf, 2, 1); /* a negative fd is ignored */
        }
    }
    hal.safe_state(hal.ctx);
    {
        const bench_counters_t *c = &g_bench.counters;
        printf("bench stopped: %u experiments, %u uploads, %u limit aborts, %u watchdog aborts, frames %u "
               "(foreign %u, malformed %u), refused %u\n", c->experiments, c->uploads, c->limit_aborts,
               c->watchdog_aborts, c->frames, c->foreign, c->malformed, c->refused);
    }
    if (xcp_can || xcp_udp != NULL)
        printf("XCP stopped: %u commands, %u error replies, %u experiments, %u lease expiries\n",
               g_xcp.counters.commands, g_xcp.counters.errors, g_xcp.counters.experiments, g_xcp.counters.lease_expiries);
    xcp_udp_close(&udp);
    if (port.fd >= 0) close(port.fd);
    return 0;
}
