/* An XCP slave (ASAM MCD-1 XCP 1.x, byte granularity, Intel byte order) beside the
 * mptsc-bench-1.0 protocol state machine (bench.h): the same experiment runner (bench_t's
 * experiment_t, its record buffer, limits and safe state), driven by calibration writes.
 *
 * Commands: CONNECT, DISCONNECT, GET_STATUS, SYNCH, GET_COMM_MODE_INFO, GET_ID (EPK),
 * SET_MTA, UPLOAD (slave block mode), SHORT_UPLOAD, DOWNLOAD, DOWNLOAD_NEXT (master block
 * mode), BUILD_CHECKSUM (XCP_CRC_32); anything else is answered ERR_CMD_UNKNOWN. No DAQ, no
 * seed and key (yet).
 *
 * Memory seen by XCP: fixed segments addressed by offset, the address extension selects the
 * segment (so the A2L does not depend on where the program is loaded):
 *
 *   ext 0  calibration (XCP_CAL_BYTES, read/write):   q11, q22, zeta, lambda, t_p float32;
 *          scenario_id, generation, cmd_crc, cmd, host_alive uint32 (offsets XCP_CAL_*)
 *   ext 1  status (XCP_STATUS_BYTES, read only):        state, outcome, limit, last_error uint8;
 *          n_samples uint32; boot_counter uint16; reserved uint16; run_generation uint32;
 *          record_crc uint32
 *   ext 2  record (EXPERIMENT_RECORD_BYTES, read only): the int16 record of experiment.h
 *   ext 3  identification (read only):                  the EPK text (GET_ID type 5, also 0)
 *
 * Writes outside ext 0 are refused (ERR_ACCESS_DENIED), addresses outside a segment are
 * ERR_OUT_OF_RANGE, a write that puts a parameter outside the range PROTOCOL.md's PARAM_*
 * frames accept is refused whole (ERR_OUT_OF_RANGE, nothing written); the parameters are
 * refused while an experiment runs. A DOWNLOAD (with its DOWNLOAD_NEXTs) is written at once.
 *
 * Commands to the runner: a write that covers `cmd` executes it (the write of cmd_crc and cmd
 * in one DOWNLOAD of 8 bytes at XCP_CAL_CMD_CRC):
 *   XCP_CMD_START  cmd_crc must equal crc32 of the calibration bytes 0..27 (q11 .. generation)
 *                  as the bench holds them, else ERR_VERIFY (last_error DIGEST_MISMATCH);
 *                  parameters outside their range or a START the runner refuses: ERR_OUT_OF_RANGE
 *   XCP_CMD_ABORT  stop a running experiment (outcome HOST_ABORT)
 *   XCP_CMD_DONE   the record was read: state IDLE
 *
 * Session: CONNECT is exclusive - refused (ERR_ACCESS_DENIED) while a mptsc-bench-1.0 session
 * holds the bench or (UDP) another peer is connected; while connected the bench refuses TAKE.
 * Every command of the connected master renews the lease (by its arrival time); when it runs
 * out (xcp_poll) a running experiment is aborted (WATCHDOG_ABORT, safe state), the master is
 * disconnected and the calibration is forgotten. Not connected, only CONNECT is answered.
 *
 * Transports: XCP on UDP (xcp_udp_on_datagram; LEN/CTR header, several packets per datagram)
 * and XCP on CAN (classic frames on two standard ids, through the HAL's can_send; received
 * frames reach xcp through bench_t's foreign-frame hook, see xcp_attach_can).
 */
#ifndef XCP_H
#define XCP_H

#include <stddef.h>
#include <stdint.h>

#include "bench.h"

#define XCP_SEG_CAL 0
#define XCP_SEG_STATUS 1
#define XCP_SEG_RECORD 2
#define XCP_SEG_ID 3

/* calibration segment layout (byte offsets, little endian) */
#define XCP_CAL_Q11 0
#define XCP_CAL_Q22 4
#define XCP_CAL_ZETA 8
#define XCP_CAL_LAMBDA 12
#define XCP_CAL_TP 16
#define XCP_CAL_SCENARIO 20
#define XCP_CAL_GENERATION 24
#define XCP_CAL_CMD_CRC 28
#define XCP_CAL_CMD 32
#define XCP_CAL_HOST_ALIVE 36
#define XCP_CAL_BYTES 40
#define XCP_CAL_DIGEST_BYTES 28 /* the bytes START's cmd_crc covers */

/* status segment layout */
#define XCP_ST_STATE 0
#define XCP_ST_OUTCOME 1
#define XCP_ST_LIMIT 2
#define XCP_ST_LAST_ERROR 3
#define XCP_ST_N_SAMPLES 4
#define XCP_ST_BOOT 8
#define XCP_ST_RUN_GENERATION 12
#define XCP_ST_RECORD_CRC 16
#define XCP_STATUS_BYTES 20

enum xcp_cmd_code { XCP_CMD_NONE = 0, XCP_CMD_START = 1, XCP_CMD_ABORT = 2, XCP_CMD_DONE = 3 };

/* XCP error codes used here */
enum xcp_err {
    XCP_ERR_CMD_SYNCH = 0x00, XCP_ERR_CMD_BUSY = 0x10, XCP_ERR_CMD_UNKNOWN = 0x20, XCP_ERR_CMD_SYNTAX = 0x21,
    XCP_ERR_OUT_OF_RANGE = 0x22, XCP_ERR_WRITE_PROTECTED = 0x23, XCP_ERR_ACCESS_DENIED = 0x24,
    XCP_ERR_ACCESS_LOCKED = 0x25, XCP_ERR_SEQUENCE = 0x29, XCP_ERR_GENERIC = 0x31, XCP_ERR_VERIFY = 0x32
};

enum xcp_transport { XCP_TL_UDP = 0, XCP_TL_CAN = 1 };

#define XCP_MAX_CTO_CAN 8
#define XCP_MAX_CTO_UDP 248
#define XCP_EPK_MAX 32
#define XCP_DEFAULT_LEASE_US 1000000u

/* sends one UDP datagram (XCP header included); 0 ok */
typedef int (*xcp_udp_send_fn)(void *ctx, const uint8_t *data, size_t len);

typedef struct xcp_counters {
    uint32_t commands, errors, ignored, lease_expiries, experiments, send_errors, foreign_peers;
} xcp_counters_t;

typedef struct xcp {
    bench_t *bench;            /* its experiment runner and HAL (plant, clock, CAN) */
    int transport;             /* enum xcp_transport */
    uint8_t max_cto;
    /* UDP */
    xcp_udp_send_fn udp_send;
    void *udp_ctx;
    uint16_t udp_ctr;
    uint64_t peer, current_peer; /* UDP peer of the session / of the packet being handled */
    /* CAN */
    uint32_t can_master_id, can_slave_id;
    /* session */
    int connected;
    uint64_t lease_us, expires_us;
    uint32_t mta;
    uint8_t mta_ext;
    /* master block mode: a DOWNLOAD being collected */
    int dl_active;
    uint32_t dl_addr;
    uint8_t dl_ext, dl_total, dl_have;
    uint8_t dl_buf[255];
    /* memory */
    uint8_t cal[XCP_CAL_BYTES];
    uint8_t state, outcome, limit, last_error;
    uint32_t n_samples, run_generation, record_crc;
    char epk[XCP_EPK_MAX];
    uint8_t epk_len;
    xcp_counters_t counters;
} xcp_t;

/* Initialise *x for bench *b (bench_init done) on transport tl; lease_us: 0 = default. The
 * EPK is "MPTSC-" and the compiled-in config hash as 8 hex digits (the A2L's). */
void xcp_init(xcp_t *x, bench_t *b, int tl, uint64_t lease_us);
/* UDP: the datagram sender (called for every reply). */
void xcp_set_udp_sender(xcp_t *x, xcp_udp_send_fn fn, void *ctx);
/* One received UDP datagram from `peer` (a port-defined id of the sender's address), arrived
 * at t_us on the HAL's clock (0 = now). */
void xcp_udp_on_datagram(xcp_t *x, const uint8_t *data, size_t len, uint64_t peer, uint64_t t_us);
/* CAN: ids (master -> slave, slave -> master); 0 ok, -1 if one lies in the bench's
 * mptsc-bench-1.0 window, they are equal or not 11-bit. Installs bench_t's foreign-frame hook,
 * so bench_poll hands frames on the master id to xcp_can_on_frame. */
int xcp_attach_can(xcp_t *x, uint32_t master_id, uint32_t slave_id);
/* 1 if the frame was XCP's (consumed), 0 if not. */
int xcp_can_on_frame(xcp_t *x, const bench_frame_t *f);
/* Lease watchdog (call in the main loop). */
void xcp_poll(xcp_t *x);
/* One 10 kHz control sample while xcp_running(x); returns the status state afterwards. */
int xcp_sample(xcp_t *x);
int xcp_running(const xcp_t *x);
/* One command packet (no transport header); replies go out on the transport. */
void xcp_on_cto(xcp_t *x, const uint8_t *pkt, size_t len, uint64_t t_us);
/* 1 if ids m, s do not overlap the window base_id .. base_id+0x1F and are distinct 11-bit ids */
int xcp_can_ids_ok(uint32_t base_id, uint32_t m, uint32_t s);
size_t xcp_sizeof(void);

#endif
