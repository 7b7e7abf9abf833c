/* The bench side of hil/protocol/PROTOCOL.md (mptsc-bench-1.0) in portable C99: the
 * protocol state machine (frames, IDENT, heartbeat and lease, parameters, START, upload,
 * replies). It drives the experiment runner (experiment.h), which runs the controller
 * (mptsc_c.h).
 *
 * One bench_t holds everything (no malloc, no OS calls, fixed buffers sized by the
 * compiled-in configuration, see bench_cfg.h). The target provides a bench_hal_t (plant I/O,
 * microsecond clock, CAN; bench_hal.h) and calls, in its main loop:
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
#include "bench_hal.h"
#include "experiment.h"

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
#define BENCH_RECORD_BYTES EXPERIMENT_RECORD_BYTES
#define BENCH_BLOCK_FRAMES 32
#define BENCH_BLOCK_BYTES (6 * BENCH_BLOCK_FRAMES)
#define BENCH_MAX_BLOCKS ((BENCH_RECORD_BYTES + BENCH_BLOCK_BYTES - 1) / BENCH_BLOCK_BYTES)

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
/* RESULT's outcome and limit codes: enum bench_outcome, enum bench_limit (experiment.h) */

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
    uint8_t run_seq;
    experiment_t exp;
    /* record and upload */
    int32_t n_rec;           /* samples of the record being uploaded */
    uint32_t record_crc;
    int has_result;
    bench_frame_t result;
    uint8_t pending[(BENCH_MAX_BLOCKS + 7) / 8]; /* blocks requested, not yet sent */
    int up_block, up_frame;  /* block being sent (-1 none), next frame in it (32 = its CRC) */
    bench_counters_t counters;
    /* another protocol beside this one (xcp.h): frames outside the window go to on_foreign
     * first (returns 1 if it took the frame); held_elsewhere: it holds the bench (TAKE refused) */
    int (*on_foreign)(void *ctx, const bench_frame_t *f);
    void *foreign_ctx;
    uint8_t held_elsewhere;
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
