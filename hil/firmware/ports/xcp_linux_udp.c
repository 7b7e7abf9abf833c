/* XCP on UDP for the Linux port (see xcp_linux_udp.h). */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "xcp_linux_udp.h"

static int udp_send(void *ctx, const uint8_t *data, size_t len)
{
    xcp_udp_port_t *u = (xcp_udp_port_t *)ctx;
    ssize_t n;
    if (u->peer_len == 0) return -1;
    n = sendto(u->fd, data, len, 0, (const struct sockaddr *)u->peer, (socklen_t)u->peer_len);
    return n == (ssize_t)len ? 0 : -1;
}

int xcp_udp_open(xcp_udp_port_t *u, xcp_t *x, const char *host_port)
{
    char host[64];
    const char *colon = strrchr(host_port, ':');
    struct sockaddr_in addr;
    long port;
    size_t hl;
    memset(u, 0, sizeof *u);
    u->fd = -1;
    if (colon == NULL || (hl = (size_t)(colon - host_port)) == 0 || hl >= sizeof host) {
        fprintf(stderr, "error: --xcp-udp wants HOST:PORT, got '%s'\n", host_port);
        return -1;
    }
    memcpy(host, host_port, hl);
    host[hl] = '\0';
    port = strtol(colon + 1, NULL, 10);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)port);
    if (port <= 0 || port > 65535 || inet_pton(AF_INET, strcmp(host, "localhost") ? host : "127.0.0.1", &addr.sin_addr) != 1) {
        fprintf(stderr, "error: --xcp-udp wants an IPv4 HOST:PORT, got '%s'\n", host_port);
        return -1;
    }
    u->fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    if (u->fd < 0 || bind(u->fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        fprintf(stderr, "error: cannot bind UDP %s: %s\n", host_port, strerror(errno));
        if (u->fd >= 0) close(u->fd);
        u->fd = -1;
        return -1;
    }
    xcp_set_udp_sender(x, udp_send, u);
    return 0;
}

void xcp_udp_pump(xcp_udp_port_t *u, xcp_t *x, int budget)
{
    uint8_t buf[2048];
    while (budget-- > 0) {
        struct sockaddr_in from;
        socklen_t fl = sizeof from;
        ssize_t n = recvfrom(u->fd, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&from, &fl);
        uint64_t peer;
        if (n < 0) return;
        memcpy(u->peer, &from, fl);
        u->peer_len = (unsigned)fl;
        peer = (uint64_t)ntohl(from.sin_addr.s_addr) << 16 | ntohs(from.sin_port);
        xcp_udp_on_datagram(x, buf, (size_t)n, peer, 0);
    }
}

void xcp_udp_close(xcp_udp_port_t *u)
{
    if (u->fd >= 0) close(u->fd);
    u->fd = -1;
}
