/* XCP on UDP for the Linux port: one non-blocking UDP socket bound to HOST:PORT, replies to
 * the sender of the last datagram (xcp.h keeps a session to one peer). */
#ifndef XCP_LINUX_UDP_H
#define XCP_LINUX_UDP_H

#include "xcp.h"

typedef struct xcp_udp_port {
    int fd;
    unsigned char peer[128]; /* struct sockaddr_storage of the last sender */
    unsigned peer_len;
} xcp_udp_port_t;

/* Bind "HOST:PORT" (IPv4); 0 ok, -1 (message on stderr). Sets x's datagram sender. */
int xcp_udp_open(xcp_udp_port_t *u, xcp_t *x, const char *host_port);
/* Read every pending datagram into x (at most `budget`). */
void xcp_udp_pump(xcp_udp_port_t *u, xcp_t *x, int budget);
void xcp_udp_close(xcp_udp_port_t *u);

#endif
