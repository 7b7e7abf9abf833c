/* The bench side of hil/protocol/PROTOCOL.md (mptsc-bench-1.0) in portable C99.
 *
 * One bench_t holds everything (no malloc, no OS calls, fixed buffers sized by the
 * compiled-in configuration, see bench_cfg.h). The target provides a bench_hal_t (plant I/O,
 * microsecond clock, CAN) and calls, in its main loop:
 *
 *   bench_poll(b)        receive pending frames (at most BENCH_RX_PER_POLL), heartbeat, lease
 *                        watchdog, upload streaming;
 *   bench_sample(b)      one 10 kHz control sample while bench_running(b) (at 100 us period
 *                        on a real bench; as fast as possible in a dry run).
 *
 * bench_on_frame(b, f) processes one received frame (what bench_poll does per frame).
 */
#ifndef BENCH_H
#define BENCH_H

#include <stddef.h>
#include <stdint.h>

#include "bench_cfg.h"
#include "mptsc_c.h"

#define BENCH_PROTOCOL "mptsc-bench-1.0"
#define BENCH_SAMPLE_US 100u        /* 10 kHz */
#define BENCH_HEARTBEAT_US 100000u  /* BENCH_HEARTBEAT period */
#define BENCH_CACHE 16              /* reply cache entries (seq commands) */
#define BENCH_CACHE_FRAMES 3        /* replies per cached command */
#define BENCH_RX_PER_POLL 16
#define BENCH_MAX_SAMPLES_PROTOCOL 49152
#if BCFG_MAX_SAMPLES > BENCH_MAX_SAMPLES_PROTOCOL
#error "scenario longer than the protocol's 49152 samples"
#endif
#define BENCH_RECORD_BYTES (BCFG_MAX_SAMPLES * 8)
#define BENCH_BLOCK_FRAMES 32
#define BENCH_BLOCK_BYTES (6 * BENCH_BLOCK_FRAMES)
#define BENCH_MAX_BLOCKS ((BENCH_RECORD_BYTES + BENCH_BLOCK_BYTES - 1) / BENCH_BLOCK_BYTES)

/* frame flags */
#define BENCH_FRAME_EXT 0x01u
#define BENCH_FRAME_RTR 0x02u
#define BENCH_FRAME_ERR 0x04u
#define BENCH_FRAME_FD 0x08u

typedef struct bench_frame {
    uint32_t id;      /* identifier (11 or 29 bit) */
    uint8_t len;      /* data bytes (0..8 classic) */
    uint8_t flags;    /* BENCH_FRAME_* */
    uint8_t data[8];
    /* arrival time on the HAL's clock_us [us] (receive timestamp of the driver), 0 = unknown;
     * the bench judges a host's lease by it, so a host frame that waited in the receive queue
     * while the bench was busy counts when it arrived (0: when it is processed). Ignored on send. */
    uint64_t t_us;
} bench_frame_t;

enum bench_offset {
    OFF_ABORT = 0x00, OFF_TAKE = 0x01, OFF_RELEASE = 0x02, OFF_START = 0x03,
    OFF_HOST_HEARTBEAT = 0x04, OFF_IDENT_REQUEST = 0x05, OFF_UPLOAD_REQUEST = 0x06,
    OFF_UPLOAD_DONE = 0x07, OFF_PARAM_Q11 = 0x08, OFF_PARAM_SCENARIO = 0x0D,
    OFF_BENCH_HEARTBEAT = 0x10, OFF_IDENT = 0x11, OFF_CMD_ACK = 0x12, OFF_ERROR = 0x13,
    OFF_PARAM_ACK = 0x14, OFF_RESULT = 0x15, OFF_UPLOAD_INFO = 0x16, OFF_UPLOAD_DATA = 0x18,
    OFF_UPLOAD_BLOCK_CRC = 0x19
};
enum bench_state { ST_IDLE = 0, ST_ARMED = 1, ST_RUNNING = 2, ST_UPLOADING = 3, ST_FAULT = 4 };
enum bench_error {
    E_NONE = 0, E_WRONG_SESSION = 1, E_NOT_TAKEN = 2, E_BAD_STATE = 3, E_BAD_VALUE = 4,
    E_PARAMS_INCOMPLETE = 5, E_DIGEST_MISMATCH = 6, E_LEASE_EXPIRED = 7, E_WATCHDOG = 8,
    E_LIMIT = 9, E_NO_RECORD = 10, E_INTERNAL = 11
};
enum bench_outcome { OUT_COMPLETE = 0, OUT_LIMIT_ABORT = 1, OUT_WATCHDOG_ABORT = 2, OUT_HOST_ABORT = 3, OUT_FAULT = 4 };
enum bench_limit { LIM_NONE = 0, LIM_POSITION = 1, LIM_CURRENT = 2, LIM_INPUT = 3, LIM_RATE = 4 };

/* What the target provides. Every function gets ctx. Plant units: % stroke, % command, A. */
typedef struct bench_hal {
    void *ctx;
    /* bring the valve to x1 = start [%] (pre-positioning) and return the input that holds
     * it there in *u_hold [%]; 0 ok, non-zero: the bench cannot (START answered BAD_VALUE) */
    int (*plant_begin)(void *ctx, double start, double *u_hold);
    double (*read_position)(void *ctx);  /* measured x1 of this sample [% stroke] */
    double (*read_current)(void *ctx);   /* coil current of this sample [A] */
    void (*write_input)(void *ctx, double u); /* command for the next sample period [%] */
    void (*safe_state)(void *ctx);       /* coil current set point 0 (spring to fail-safe) */
    uint64_t (*clock_us)(void *ctx);     /* monotonic microseconds */
    /* 0: sent; non-zero: not sent now (TX queue full / bus off): the bench retries upload
     * frames later and counts other frames as send errors */
    int (*can_send)(void *ctx, const bench_frame_t *f);
    int (*can_recv)(void *ctx, bench_frame_t *f); /* 1: got a frame, 0: none pending */
} bench_hal_t;

typedef struct bench_counters {
    uint32_t frames, foreign, malformed, unexpected, refused, duplicates;
    uint32_t experiments, limit_aborts, watchdog_aborts, host_aborts, uploads, send_errors, faults;
    uint32_t errors[12]; /* ERROR replies by code */
} bench_counters_t;

typedef struct bench_cache_entry {
    uint8_t used, offset, n;
    uint8_t data[8];
    bench_frame_t replies[BENCH_CACHE_FRAMES];
} bench_cache_entry_t;

typedef struct bench {
    const bench_hal_t *hal;
    uint16_t base_id, boot_counter;
    uint8_t state, last_error, last_outcome, last_limit;
    /* session */
    uint32_t owner;
    uint64_t lease_us, expires_us, next_hb_us;
    /* parameters as received: float32 bits (q11, q22, zeta, lambda, t_p) and scenario id */
    uint32_t param_bits[6];
    uint8_t param_written;  /* bit i: parameter i written since the last IDLE */
    bench_cache_entry_t cache[BENCH_CACHE];
    int cache_next;
    /* experiment */
    uint32_t run_owner;
    uint8_t run_seq, fault_pending;
    int32_t scenario, k, n_total, n_rec;
    double start, target, u;
    double inputs[BCFG_NU], v_prev; /* this sample's candidates, the previous input (rate) */
    double xhat[BCFG_PO], xnew[BCFG_PO], z[BCFG_PC], x_f[BCFG_PC]; /* observer, step inputs */
    real_t rz[BCFG_PC], rx_f[BCFG_PC];                               /* as the step sees them */
    mptsc_tables_t tables[BCFG_N_MODELS]; /* one table set per local model (built at START) */
    int model;                            /* the local model of the last sample */
    mptsc_work_t work;
    /* record and upload */
    uint8_t record[BENCH_RECORD_BYTES];
    uint32_t record_crc;
    int has_result;
    bench_frame_t result;
    uint8_t pending[(BENCH_MAX_BLOCKS + 7) / 8]; /* blocks requested, not yet sent */
    int up_block, up_frame;  /* block being sent (-1 none), next frame in it (32 = its CRC) */
    bench_counters_t counters;
} bench_t;

/* Initialise *b (everything forgotten, state IDLE). */
void bench_init(bench_t *b, const bench_hal_t *hal, uint16_t base_id, uint16_t boot_counter);
/* Reboot: safe state, everything forgotten, boot counter + 1. */
void bench_reset(bench_t *b);
void bench_on_frame(bench_t *b, const bench_frame_t *f);
void bench_poll(bench_t *b);
/* One control sample while RUNNING; returns the state afterwards. */
int bench_sample(bench_t *b);
int bench_running(const bench_t *b);
/* 1 while upload frames wait to be sent (the loop should call bench_poll again soon). */
int bench_tx_pending(const bench_t *b);

/* what BENCH_HEARTBEAT reports: state, last_error, boot_counter, session owner */
void bench_status(const bench_t *b, uint32_t out[4]);
const bench_counters_t *bench_counters(const bench_t *b);

/* helpers shared with ports and tools */
size_t bench_sizeof(void);
uint32_t bench_param_digest(const uint32_t bits[6]);

#endif
