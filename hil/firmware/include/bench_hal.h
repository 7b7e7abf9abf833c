/* What the target provides to the bench (bench.h) and to the experiment runner
 * (experiment.h): plant I/O, a microsecond clock and CAN, one bench_hal_t.
 *
 * The experiment runner uses the plant entries only (plant_begin, read_position,
 * read_current, write_input, safe_state); the protocol state machine uses the clock, CAN
 * and safe_state.
 */
#ifndef BENCH_HAL_H
#define BENCH_HAL_H

#include <stdint.h>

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

/* Every function gets ctx. Plant units: % stroke, % command, A. */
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

#endif
