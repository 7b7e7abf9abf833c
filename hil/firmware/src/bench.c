/* The protocol state machine (hil/protocol/PROTOCOL.md): frames, IDENT, heartbeat and lease,
 * parameters, START, upload, replies. The experiment itself is experiment.c's. */
#include <math.h>
#include <string.h>

#include "bench.h"
#include "crc32.h"

#define N_PARAMS 6
#define ALL_PARAMS 0x3Fu

static uint32_t get_u32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static void put_u32(uint8_t *p, uint32_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24); }
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }

static float bits_to_f32(uint32_t bits) { float f; memcpy(&f, &bits, sizeof f); return f; }

size_t bench_sizeof(void) { return sizeof(bench_t); }

uint32_t bench_param_digest(const uint32_t bits[6])
{
    uint8_t buf[24];
    int i;
    for (i = 0; i < N_PARAMS; ++i) put_u32(buf + 4 * i, bits[i]);
    return crc32_update(0, buf, sizeof buf) & 0xFFFFu;
}

static uint64_t now_us(const bench_t *b) { return b->hal->clock_us(b->hal->ctx); }

/* ------------------------------------------------------------------ frames out */
static bench_frame_t frame(const bench_t *b, int off)
{
    bench_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = (uint32_t)b->base_id + (uint32_t)off;
    f.len = 8;
    return f;
}

static void send(bench_t *b, const bench_frame_t *f)
{
    if (b->hal->can_send(b->hal->ctx, f) != 0) b->counters.send_errors++;
}

static bench_frame_t heartbeat(const bench_t *b)
{
    bench_frame_t f = frame(b, OFF_BENCH_HEARTBEAT);
    f.data[0] = b->state;
    f.data[1] = b->last_error;
    put_u16(f.data + 2, b->boot_counter);
    put_u32(f.data + 4, b->owner);
    return f;
}

static bench_frame_t ident(const bench_t *b)
{
    bench_frame_t f = frame(b, OFF_IDENT);
    put_u32(f.data, bench_cfg.config_hash);
    put_u32(f.data + 4, bench_cfg.dbc_hash);
    return f;
}

static bench_frame_t ack(const bench_t *b, int off, uint32_t sid, uint8_t seq)
{
    bench_frame_t f = frame(b, OFF_CMD_ACK);
    put_u32(f.data, sid);
    f.data[4] = (uint8_t)off;
    f.data[5] = seq;
    f.data[6] = b->state;
    return f;
}

static bench_frame_t error(bench_t *b, int off, uint32_t sid, uint8_t seq, int code)
{
    bench_frame_t f = frame(b, OFF_ERROR);
    b->counters.refused++;
    b->counters.errors[code]++;
    put_u32(f.data, sid);
    f.data[4] = (uint8_t)off;
    f.data[5] = seq;
    f.data[6] = (uint8_t)code;
    f.data[7] = b->state;
    return f;
}

static uint16_t duration_ms(int32_t n_rec)
{
    double ms = nearbyint(n_rec * 1000.0 / 10000.0);
    return ms > 65535.0 ? 0xFFFFu : (uint16_t)ms;
}

/* RESULT of a run that recorded n_rec samples */
static bench_frame_t result(const bench_t *b, uint32_t sid, int outcome, int limit, int32_t n_rec)
{
    bench_frame_t f = frame(b, OFF_RESULT);
    put_u32(f.data, sid);
    f.data[4] = (uint8_t)outcome;
    f.data[5] = (uint8_t)limit;
    put_u16(f.data + 6, duration_ms(n_rec));
    return f;
}

static bench_frame_t upload_info(const bench_t *b)
{
    bench_frame_t f = frame(b, OFF_UPLOAD_INFO);
    put_u32(f.data, (uint32_t)b->n_rec);
    put_u32(f.data + 4, b->record_crc);
    return f;
}

/* a list of replies (at most BENCH_CACHE_FRAMES) */
typedef struct replies { int n; bench_frame_t f[BENCH_CACHE_FRAMES]; } replies_t;
static void add(replies_t *r, bench_frame_t f) { if (r->n < BENCH_CACHE_FRAMES) r->f[r->n++] = f; }

/* ------------------------------------------------------------------ state */
static void clear_upload(bench_t *b)
{
    memset(b->pending, 0, sizeof b->pending);
    b->up_block = -1;
    b->up_frame = 0;
}

static void to_idle(bench_t *b)
{
    b->state = ST_IDLE;
    b->param_written = 0;
    b->has_result = 0;
    b->n_rec = 0;
    b->record_crc = 0;
    clear_upload(b);
}

void bench_init(bench_t *b, const bench_hal_t *hal, uint16_t base_id, uint16_t boot_counter)
{
    memset(b, 0, sizeof *b);
    b->hal = hal;
    experiment_init(&b->exp, hal);
    b->base_id = base_id;
    b->boot_counter = boot_counter;
    b->lease_us = 1000000u;
    to_idle(b);
}

void bench_reset(bench_t *b)
{
    const bench_hal_t *hal = b->hal;
    uint16_t base = b->base_id, boot = (uint16_t)(b->boot_counter + 1u);
    int (*on_foreign)(void *, const bench_frame_t *) = b->on_foreign;
    void *foreign_ctx = b->foreign_ctx;
    hal->safe_state(hal->ctx);
    bench_init(b, hal, base, boot);
    b->on_foreign = on_foreign; /* the other protocol stays attached */
    b->foreign_ctx = foreign_ctx;
}

int bench_running(const bench_t *b) { return b->state == ST_RUNNING; }

/* ------------------------------------------------------------------ experiment end */
static int n_blocks(const bench_t *b)
{
    return (b->n_rec * 8 + BENCH_BLOCK_BYTES - 1) / BENCH_BLOCK_BYTES;
}

static void fault(bench_t *b, replies_t *out)
{
    b->hal->safe_state(b->hal->ctx);
    b->state = ST_FAULT;
    b->last_error = E_INTERNAL;
    b->counters.faults++;
    clear_upload(b);
    b->has_result = 0;
    if (b->owner) add(out, result(b, b->owner, OUT_FAULT, LIM_NONE, b->n_rec));
}

/* After the experiment stopped (the runner has put the valve in the safe state): RESULT,
 * UPLOAD_INFO, state UPLOADING (ERROR(LIMIT) first after a limit; FAULT if the record holds a
 * value outside its int16 range). */
static void finish(bench_t *b, replies_t *out)
{
    const experiment_result_t *r = experiment_result(&b->exp);
    const int outcome = r->outcome, limit = r->limit;
    size_t n_bytes;
    const uint8_t *record = experiment_record(&b->exp, &n_bytes);
    b->last_outcome = (uint8_t)outcome;
    b->last_limit = (uint8_t)limit;
    b->n_rec = r->n_rec;
    if (outcome == OUT_LIMIT_ABORT) {
        b->counters.limit_aborts++;
        b->last_error = E_LIMIT;
    }
    if (r->record_fault) {
        fault(b, out);
        return;
    }
    b->record_crc = crc32_update(0, record, n_bytes);
    b->result = result(b, b->run_owner, outcome, limit, b->n_rec);
    b->has_result = 1;
    b->state = ST_UPLOADING;
    clear_upload(b);
    if (outcome == OUT_LIMIT_ABORT) {
        /* fault notification: ERROR(LIMIT) against the START */
        bench_frame_t f = frame(b, OFF_ERROR);
        put_u32(f.data, b->run_owner);
        f.data[4] = OFF_START;
        f.data[5] = b->run_seq;
        f.data[6] = E_LIMIT;
        f.data[7] = ST_UPLOADING;
        add(out, f);
    }
    add(out, b->result);
    add(out, upload_info(b));
}

static void host_abort(bench_t *b, replies_t *out)
{
    b->counters.host_aborts++;
    experiment_abort(&b->exp, OUT_HOST_ABORT);
    finish(b, out);
}

static void check_lease(bench_t *b, uint64_t now)
{
    if (b->owner && now >= b->expires_us) {
        uint32_t owner = b->owner;
        b->owner = 0;
        if (b->state == ST_FAULT) return; /* FAULT is left only by a reset */
        if (b->state == ST_RUNNING) {
            bench_frame_t f;
            experiment_abort(&b->exp, OUT_WATCHDOG_ABORT);
            b->counters.watchdog_aborts++;
            f = result(b, owner, OUT_WATCHDOG_ABORT, LIM_NONE, experiment_result(&b->exp)->n_rec);
            send(b, &f);
            b->last_outcome = OUT_WATCHDOG_ABORT;
            b->last_error = E_WATCHDOG;
        } else {
            b->last_error = E_LEASE_EXPIRED;
        }
        to_idle(b);
    }
}

/* Lease.check: may sid command the bench? Renews the lease if so. */
static int lease_check(bench_t *b, uint32_t sid, uint64_t now)
{
    if (b->owner && now >= b->expires_us) b->owner = 0;
    if (b->owner == 0) return E_NOT_TAKEN;
    if (sid != b->owner) return E_WRONG_SESSION;
    b->expires_us = now + b->lease_us;
    return E_NONE;
}

/* ------------------------------------------------------------------ experiment start */
static int begin(bench_t *b)
{
    experiment_params_t p;
    p.q11 = (double)bits_to_f32(b->param_bits[0]);
    p.q22 = (double)bits_to_f32(b->param_bits[1]);
    p.zeta = (double)bits_to_f32(b->param_bits[2]);
    p.lambda = (double)bits_to_f32(b->param_bits[3]);
    p.t_p = (double)bits_to_f32(b->param_bits[4]);
    return experiment_begin(&b->exp, &p, b->param_bits[5]);
}

/* ------------------------------------------------------------------ commands */
static void on_param(bench_t *b, int off, const uint8_t *d, uint32_t sid, replies_t *out)
{
    static const double LO[5] = {0.0, 0.0, 0.0, 1e-6, 1e-6};
    static const double HI[5] = {1e30, 1e30, 1e30, 1000.0, 10.0};
    int idx = off - OFF_PARAM_Q11, ok;
    uint32_t bits = get_u32(d + 4);
    bench_frame_t f;
    if (b->state != ST_IDLE && b->state != ST_ARMED) { add(out, error(b, off, sid, 0, E_BAD_STATE)); return; }
    if (idx == 5) {
        ok = bits < (uint32_t)BCFG_N_SCEN;
    } else {
        double v = (double)bits_to_f32(bits);
        ok = isfinite(v) && LO[idx] <= v && v <= HI[idx];
    }
    if (!ok) { add(out, error(b, off, sid, 0, E_BAD_VALUE)); return; }
    b->param_bits[idx] = bits;
    b->param_written |= (uint8_t)(1u << idx);
    if (b->param_written == ALL_PARAMS) b->state = ST_ARMED;
    f = frame(b, OFF_PARAM_ACK);
    f.data[0] = (uint8_t)idx;
    put_u32(f.data + 4, bits);
    add(out, f);
}

static void on_start(bench_t *b, const uint8_t *d, uint32_t sid, uint8_t seq, replies_t *out)
{
    if (b->state == ST_IDLE) { add(out, error(b, OFF_START, sid, seq, E_PARAMS_INCOMPLETE)); return; }
    if (b->state != ST_ARMED) { add(out, error(b, OFF_START, sid, seq, E_BAD_STATE)); return; }
    if (bench_param_digest(b->param_bits) != get_u16(d + 6)) { add(out, error(b, OFF_START, sid, seq, E_DIGEST_MISMATCH)); return; }
    if (begin(b) != 0) { add(out, error(b, OFF_START, sid, seq, E_BAD_VALUE)); return; }
    b->state = ST_RUNNING;
    b->run_owner = sid;
    b->run_seq = seq;
    b->counters.experiments++;
    b->last_outcome = OUT_COMPLETE;
    b->last_limit = LIM_NONE;
    add(out, ack(b, OFF_START, sid, seq));
}

static void on_upload_request(bench_t *b, const uint8_t *d, uint32_t sid, replies_t *out)
{
    int base = get_u16(d + 4), mask = get_u16(d + 6), i, nb;
    if (b->state != ST_UPLOADING) { add(out, error(b, OFF_UPLOAD_REQUEST, sid, 0, E_NO_RECORD)); return; }
    if (mask == 0) {
        if (b->has_result) add(out, b->result);
        add(out, upload_info(b));
        return;
    }
    nb = n_blocks(b);
    for (i = 0; i < 16; ++i) {
        int blk = base + i;
        if ((mask >> i & 1) && blk < nb) b->pending[blk >> 3] |= (uint8_t)(1u << (blk & 7));
    }
}

static void dispatch(bench_t *b, int off, const uint8_t *d, uint64_t now, replies_t *out)
{
    uint32_t sid = get_u32(d);
    uint8_t seq = (off <= OFF_UPLOAD_DONE && off != OFF_UPLOAD_REQUEST) ? d[4] : 0;
    int err;
    if (off == OFF_IDENT_REQUEST) { add(out, ident(b)); return; }
    if (off == OFF_TAKE) {
        uint16_t lease_ms = get_u16(d + 6);
        if (b->owner && now >= b->expires_us) b->owner = 0;
        if (sid == 0 || lease_ms < 100 || lease_ms > 60000) err = E_BAD_VALUE;
        else if (b->held_elsewhere || (b->owner != 0 && b->owner != sid)) err = E_WRONG_SESSION;
        else err = E_NONE;
        if (err != E_NONE) { add(out, error(b, off, sid, seq, err)); return; }
        b->owner = sid;
        b->lease_us = (uint64_t)lease_ms * 1000u;
        b->expires_us = now + b->lease_us;
        b->last_error = E_NONE;
        add(out, ack(b, off, sid, seq));
        add(out, ident(b));
        return;
    }
    err = lease_check(b, sid, now);
    if (err != E_NONE) { add(out, error(b, off, sid, seq, err)); return; }
    switch (off) {
    case OFF_HOST_HEARTBEAT:
        return;
    case OFF_RELEASE:
        if (b->state == ST_RUNNING) {
            replies_t dropped = {0, {{0, 0, 0, {0}, 0}}};
            host_abort(b, &dropped); /* as the Python endpoint: no RESULT, the session ends */
        }
        to_idle(b);
        b->owner = 0;
        add(out, ack(b, off, sid, seq));
        return;
    case OFF_START:
        on_start(b, d, sid, seq, out);
        return;
    case OFF_ABORT:
        add(out, ack(b, off, sid, seq));
        if (b->state == ST_RUNNING) host_abort(b, out);
        return;
    case OFF_UPLOAD_REQUEST:
        on_upload_request(b, d, sid, out);
        return;
    case OFF_UPLOAD_DONE:
        if (b->state != ST_UPLOADING) { add(out, error(b, off, sid, seq, E_BAD_STATE)); return; }
        b->counters.uploads++;
        to_idle(b);
        add(out, ack(b, off, sid, seq));
        return;
    default:
        if (off >= OFF_PARAM_Q11 && off <= OFF_PARAM_SCENARIO) { on_param(b, off, d, sid, out); return; }
        add(out, error(b, off, sid, seq, E_BAD_STATE));
    }
}

static int is_seq_command(int off)
{
    return off == OFF_TAKE || off == OFF_RELEASE || off == OFF_START || off == OFF_ABORT || off == OFF_UPLOAD_DONE;
}

static int known_offset(int off)
{
    return (off >= 0x00 && off <= 0x0D) || (off >= 0x10 && off <= 0x16) || off == 0x18 || off == 0x19;
}

void bench_on_frame(bench_t *b, const bench_frame_t *f)
{
    replies_t out;
    uint64_t now;
    int off, i;
    uint32_t sid;
    b->counters.frames++;
    if (f->flags & (BENCH_FRAME_EXT | BENCH_FRAME_RTR | BENCH_FRAME_ERR | BENCH_FRAME_FD)
        || f->id < b->base_id || f->id >= (uint32_t)b->base_id + 0x20u) {
        if (b->on_foreign != NULL && b->on_foreign(b->foreign_ctx, f)) return;
        b->counters.foreign++;
        return;
    }
    off = (int)(f->id - b->base_id);
    if (!known_offset(off) || f->len != 8) { b->counters.malformed++; return; }
    if (off >= OFF_BENCH_HEARTBEAT) { b->counters.unexpected++; return; }
    now = now_us(b);
    if (f->t_us != 0 && f->t_us < now) now = f->t_us; /* the lease is judged at arrival */
    check_lease(b, now);
    out.n = 0;
    sid = get_u32(f->data);
    if (b->state == ST_FAULT) {
        uint8_t seq = (off <= OFF_UPLOAD_DONE && off != OFF_UPLOAD_REQUEST) ? f->data[4] : 0;
        bench_frame_t r = off == OFF_IDENT_REQUEST ? ident(b) : error(b, off, sid, seq, E_INTERNAL);
        send(b, &r);
        return;
    }
    if (is_seq_command(off) && b->owner != 0 && b->owner == sid) {
        for (i = 0; i < BENCH_CACHE; ++i) {
            bench_cache_entry_t *c = &b->cache[i];
            if (c->used && c->offset == off && memcmp(c->data, f->data, 8) == 0) {
                int j;
                b->counters.duplicates++;
                lease_check(b, sid, now);
                for (j = 0; j < c->n; ++j) send(b, &c->replies[j]);
                return;
            }
        }
    }
    dispatch(b, off, f->data, now, &out);
    if (is_seq_command(off)) {
        bench_cache_entry_t *c = NULL;
        for (i = 0; i < BENCH_CACHE; ++i)
            if (b->cache[i].used && b->cache[i].offset == off && memcmp(b->cache[i].data, f->data, 8) == 0)
                c = &b->cache[i];
        if (c == NULL) { /* a new key takes the oldest slot (insertion order) */
            c = &b->cache[b->cache_next];
            b->cache_next = (b->cache_next + 1) % BENCH_CACHE;
        }
        c->used = 1;
        c->offset = (uint8_t)off;
        memcpy(c->data, f->data, 8);
        c->n = (uint8_t)out.n;
        memcpy(c->replies, out.f, sizeof out.f);
    }
    for (i = 0; i < out.n; ++i) send(b, &out.f[i]);
}

/* ------------------------------------------------------------------ upload stream */
int bench_tx_pending(const bench_t *b)
{
    size_t i;
    if (b->up_block >= 0) return 1;
    for (i = 0; i < sizeof b->pending; ++i)
        if (b->pending[i]) return 1;
    return 0;
}

static void stream(bench_t *b, int budget)
{
    const int nbytes = b->n_rec * 8;
    while (budget-- > 0) {
        int first, len, nfr;
        bench_frame_t f;
        if (b->up_block < 0) {
            int blk, nb = n_blocks(b);
            for (blk = 0; blk < nb; ++blk)
                if (b->pending[blk >> 3] >> (blk & 7) & 1) break;
            if (blk >= nb) { memset(b->pending, 0, sizeof b->pending); return; }
            b->pending[blk >> 3] &= (uint8_t)~(1u << (blk & 7));
            b->up_block = blk;
            b->up_frame = 0;
        }
        first = b->up_block * BENCH_BLOCK_BYTES;
        len = nbytes - first < BENCH_BLOCK_BYTES ? nbytes - first : BENCH_BLOCK_BYTES;
        nfr = (len + 5) / 6;
        if (b->up_frame < nfr) {
            int off = first + 6 * b->up_frame, n = nbytes - off < 6 ? nbytes - off : 6;
            f = frame(b, OFF_UPLOAD_DATA);
            put_u16(f.data, (uint16_t)(b->up_block * BENCH_BLOCK_FRAMES + b->up_frame));
            memcpy(f.data + 2, experiment_record(&b->exp, NULL) + off, (size_t)n);
        } else {
            f = frame(b, OFF_UPLOAD_BLOCK_CRC);
            put_u16(f.data, (uint16_t)b->up_block);
            f.data[2] = (uint8_t)nfr;
            put_u32(f.data + 4, crc32_update(0, experiment_record(&b->exp, NULL) + first, (size_t)len));
        }
        if (b->hal->can_send(b->hal->ctx, &f) != 0) return; /* TX queue full: retry later */
        if (++b->up_frame > nfr) b->up_block = -1;
    }
}

void bench_poll(bench_t *b)
{
    bench_frame_t f;
    uint64_t now = now_us(b), last_arrival = 0;
    int i;
    if (now >= b->next_hb_us) {
        f = heartbeat(b);
        send(b, &f);
        b->next_hb_us = now + BENCH_HEARTBEAT_US;
    }
    for (i = 0; i < BENCH_RX_PER_POLL && b->hal->can_recv(b->hal->ctx, &f) == 1; ++i) {
        bench_on_frame(b, &f);
        last_arrival = f.t_us;
    }
    /* the lease runs out now - unless frames are still queued (the RX budget is spent): then
     * only as of the last frame's arrival, as a heartbeat still queued may renew it */
    now = now_us(b);
    if (i == BENCH_RX_PER_POLL && last_arrival != 0 && last_arrival < now) now = last_arrival;
    check_lease(b, now);
    if (b->state == ST_UPLOADING) stream(b, 256);
}

/* ------------------------------------------------------------------ the 10 kHz sample */
int bench_sample(bench_t *b)
{
    if (b->state != ST_RUNNING) return b->state;
    if (experiment_sample(&b->exp) != EXP_RUNNING) {
        replies_t out;
        int i;
        out.n = 0;
        finish(b, &out);
        for (i = 0; i < out.n; ++i) send(b, &out.f[i]);
    }
    return b->state;
}

const bench_counters_t *bench_counters(const bench_t *b) { return &b->counters; }

void bench_status(const bench_t *b, uint32_t out[4])
{
    out[0] = b->state;
    out[1] = b->last_error;
    out[2] = b->boot_counter;
    out[3] = b->owner;
}
