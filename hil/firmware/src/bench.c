/* The protocol state machine and the experiment runner (hil/protocol/PROTOCOL.md). */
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

static uint16_t duration_ms(const bench_t *b)
{
    double ms = nearbyint(b->n_rec * 1000.0 / 10000.0);
    return ms > 65535.0 ? 0xFFFFu : (uint16_t)ms;
}

static bench_frame_t result(const bench_t *b, uint32_t sid, int outcome, int limit)
{
    bench_frame_t f = frame(b, OFF_RESULT);
    put_u32(f.data, sid);
    f.data[4] = (uint8_t)outcome;
    f.data[5] = (uint8_t)limit;
    put_u16(f.data + 6, duration_ms(b));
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
    b->base_id = base_id;
    b->boot_counter = boot_counter;
    b->lease_us = 1000000u;
    to_idle(b);
}

void bench_reset(bench_t *b)
{
    const bench_hal_t *hal = b->hal;
    uint16_t base = b->base_id, boot = (uint16_t)(b->boot_counter + 1u);
    hal->safe_state(hal->ctx);
    bench_init(b, hal, base, boot);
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
    if (b->owner) add(out, result(b, b->owner, OUT_FAULT, LIM_NONE));
}

/* RESULT, UPLOAD_INFO, state UPLOADING (ERROR(LIMIT) first after a limit; FAULT if the
 * record holds a value outside its int16 range). The valve is in the safe state. */
static void finish(bench_t *b, int outcome, int limit, replies_t *out)
{
    b->hal->safe_state(b->hal->ctx);
    b->last_outcome = (uint8_t)outcome;
    b->last_limit = (uint8_t)limit;
    if (outcome == OUT_LIMIT_ABORT) {
        b->counters.limit_aborts++;
        b->last_error = E_LIMIT;
    }
    if (b->fault_pending) {
        fault(b, out);
        return;
    }
    b->record_crc = crc32_update(0, b->record, (size_t)b->n_rec * 8u);
    b->result = result(b, b->run_owner, outcome, limit);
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
    finish(b, OUT_HOST_ABORT, LIM_NONE, out);
}

static void check_lease(bench_t *b, uint64_t now)
{
    if (b->owner && now >= b->expires_us) {
        uint32_t owner = b->owner;
        b->owner = 0;
        if (b->state == ST_FAULT) return; /* FAULT is left only by a reset */
        if (b->state == ST_RUNNING) {
            bench_frame_t f;
            b->hal->safe_state(b->hal->ctx);
            b->counters.watchdog_aborts++;
            f = result(b, owner, OUT_WATCHDOG_ABORT, LIM_NONE);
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
    double p[5], u0 = 0.0, dstart;
    int i;
    uint32_t sc = b->param_bits[5];
    for (i = 0; i < 5; ++i) p[i] = (double)bits_to_f32(b->param_bits[i]);
    if (sc >= (uint32_t)BCFG_N_SCEN) return -1;
    if (bench_cfg.sc_steps[sc] > BCFG_MAX_SAMPLES) return -1;
    /* every local model's tables (tuning.sim.sim_model.SimModel.prepare refuses the candidate
     * if any of them is not finite) */
    for (i = 0; i < BCFG_N_MODELS; ++i)
        if (mptsc_build_tables(&b->tables[i], i, p[0], p[1], p[2], p[3], p[4]) != 0) return -1;
    b->model = 0;
    b->scenario = (int32_t)sc;
    b->start = bench_cfg.sc_start[sc];
    b->target = bench_cfg.sc_target[sc];
    if (b->hal->plant_begin(b->hal->ctx, b->start, &u0) != 0 || !isfinite(u0)) return -1;
    /* tuning.sim.closed_loop.initial_xhat: the model equilibrium at start (+ the disturbance that
     * explains the holding input) */
    dstart = b->start - bench_cfg.x_op;
    for (i = 0; i < BCFG_PO; ++i) b->xhat[i] = 0.0;
    for (i = 0; i < BCFG_PM; ++i) b->xhat[i] = dstart * bench_cfg.eq1[0][i];
#if BCFG_INPUT_RATE
    if (BCFG_PO > BCFG_PM) b->xhat[BCFG_PO - 1] = dstart * bench_cfg.eq1[0][BCFG_PM] - (u0 - bench_cfg.u_op);
#endif
    b->u = u0;
    b->v_prev = 0.0;
    for (i = 0; i < BCFG_NU; ++i) b->inputs[i] = bench_cfg.inputs[i];
    b->k = 0;
    b->n_rec = 0;
    b->n_total = bench_cfg.n_pre + bench_cfg.sc_steps[sc];
    b->fault_pending = 0;
    return 0;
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
        else if (b->owner != 0 && b->owner != sid) err = E_WRONG_SESSION;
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
            memcpy(f.data + 2, b->record + off, (size_t)n);
        } else {
            f = frame(b, OFF_UPLOAD_BLOCK_CRC);
            put_u16(f.data, (uint16_t)b->up_block);
            f.data[2] = (uint8_t)nfr;
            put_u32(f.data + 4, crc32_update(0, b->record + first, (size_t)len));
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
static int store(uint8_t *p, double value, double scale)
{
    double raw = nearbyint(value / scale);
    if (!(raw >= -32768.0 && raw <= 32767.0)) return -1;
    put_u16(p, (uint16_t)(int16_t)raw);
    return 0;
}

int bench_sample(bench_t *b)
{
    replies_t out;
    double ref, y, a, v;
    int i, j, idx, limit = LIM_NONE;
    mptsc_tables_t *t;
    if (b->state != ST_RUNNING) return b->state;
    out.n = 0;
    ref = b->k < bench_cfg.n_pre ? b->start : b->target;
    y = b->hal->read_position(b->hal->ctx);
    a = b->hal->read_current(b->hal->ctx);
    /* tuning.sim.closed_loop.mptsc_decision (same steps, same order): the scheduled model's
     * tables and target */
    b->model = mptsc_schedule(ref - bench_cfg.x_op, b->xhat[0]);
    t = &b->tables[b->model];
    for (i = 0; i < BCFG_PC; ++i) b->x_f[i] = (ref - bench_cfg.x_op) * bench_cfg.eq1[b->model][i];
    for (i = 0; i < BCFG_PM; ++i) b->z[i] = b->xhat[i];
#if BCFG_INPUT_RATE
    b->z[BCFG_PM] = b->u - bench_cfg.u_op;
    if (BCFG_PO > BCFG_PM) {
        b->z[BCFG_PM] += b->xhat[BCFG_PO - 1];
#if BCFG_SHIFT_BOUNDS
        /* bound_applied_input: the u bounds of u + d move with the disturbance estimate */
        t->rx_min[BCFG_PM] = (real_t)(bench_cfg.u_min - bench_cfg.u_op + b->xhat[BCFG_PO - 1]);
        t->rx_max[BCFG_PM] = (real_t)(bench_cfg.u_max - bench_cfg.u_op + b->xhat[BCFG_PO - 1]);
#endif
    }
#endif
#if BCFG_ADAPTIVE
    /* mptsc.adaptive_inputs.fill_adaptive_inputs: coarse grid + fine grid around v_prev */
    {
        const int n_coarse = (int)bench_cfg.pattern[0], last = n_coarse - 1, m = (BCFG_NU - n_coarse - 1) / 2;
        const double step = bench_cfg.pattern[1], lo = bench_cfg.pattern[2], hi = bench_cfg.pattern[3];
        const double ratio = bench_cfg.pattern[4], spacing = (hi - lo) / last;
        for (i = 0; i < last; ++i) b->inputs[i] = i * spacing + lo;
        b->inputs[last] = hi;
        if (ratio == 0.0) {
            for (i = 0; i < BCFG_NU - n_coarse; ++i) {
                double c = b->v_prev + (i - m) * step;
                b->inputs[n_coarse + i] = c < lo ? lo : (c > hi ? hi : c);
            }
        } else { /* geometric: v_prev, v_prev +- step ratio^(k-1), by repeated multiplication */
            double d = step, c = b->v_prev;
            b->inputs[n_coarse + m] = c < lo ? lo : (c > hi ? hi : c);
            for (i = 1; i <= m; ++i) {
                c = b->v_prev + d;
                b->inputs[n_coarse + m + i] = c < lo ? lo : (c > hi ? hi : c);
                c = b->v_prev - d;
                b->inputs[n_coarse + m - i] = c < lo ? lo : (c > hi ? hi : c);
                d = d * ratio;
            }
        }
        for (i = 0; i < BCFG_NU; ++i) t->rinputs[i] = (real_t)b->inputs[i];
    }
#endif
    for (i = 0; i < BCFG_PC; ++i) { b->rz[i] = (real_t)b->z[i]; b->rx_f[i] = (real_t)b->x_f[i]; }
    idx = mptsc_select(t, b->rz, b->rx_f, &b->work);
    v = b->inputs[idx];
    b->v_prev = v;
#if BCFG_INPUT_RATE
    {
        double un = b->u + v * bench_cfg.dt;
        if (bench_cfg.u_min > un) un = bench_cfg.u_min;
        if (un > bench_cfg.u_max) un = bench_cfg.u_max;
        b->u = un;
    }
#else
    b->u = v;
#endif
    j = b->k - bench_cfg.n_pre;
    if (j >= 0) {
        uint8_t *p = b->record + 8 * j;
        if (store(p, ref, 0.005) | store(p + 2, y, 0.005) | store(p + 4, b->u, 0.005) | store(p + 6, a, 1e-4))
            b->fault_pending = 1; /* must not clip silently: FAULT at the end of the run */
        b->n_rec = j + 1;
    }
    if (!(fabs(y) <= bench_cfg.position_limit)) limit = LIM_POSITION;
    else if (!(fabs(a) <= bench_cfg.current_limit)) limit = LIM_CURRENT;
    if (limit != LIM_NONE) {
        finish(b, OUT_LIMIT_ABORT, limit, &out);
    } else {
        b->hal->write_input(b->hal->ctx, b->u);
        /* tuning.sim.closed_loop.observer_update (predictor form) */
        {
            double innovation = (y - bench_cfg.x_op) - b->xhat[0];
            int m;
            for (i = 0; i < BCFG_PO; ++i) {
                double s = bench_cfg.obs_Gamma[i] * (b->u - bench_cfg.u_op) + bench_cfg.obs_L[i] * innovation;
                for (m = 0; m < BCFG_PO; ++m) s += bench_cfg.obs_Phi[i][m] * b->xhat[m];
                b->xnew[i] = s;
            }
            for (i = 0; i < BCFG_PO; ++i) b->xhat[i] = b->xnew[i];
        }
        b->k++;
        if (!isfinite(b->xhat[0]) || !(fabs(b->xhat[0]) < 1e12)) {
            /* a diverging loop counts as a position limit; its last sample is dropped */
            if (j >= 0) b->n_rec = j;
            finish(b, OUT_LIMIT_ABORT, LIM_POSITION, &out);
        } else if (b->k >= b->n_total) {
            finish(b, OUT_COMPLETE, LIM_NONE, &out);
        }
    }
    for (i = 0; i < out.n; ++i) send(b, &out.f[i]);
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
