/* The XCP slave (see xcp.h): commands, the segment map, the calibration-driven experiment
 * (the runner of experiment.h, as bench.c drives it), lease watchdog, UDP and CAN framing. */
#include <math.h>
#include <string.h>

#include "crc32.h"
#include "xcp.h"

/* command codes (XCP 1.x) */
#define CC_CONNECT 0xFF
#define CC_DISCONNECT 0xFE
#define CC_GET_STATUS 0xFD
#define CC_SYNCH 0xFC
#define CC_GET_COMM_MODE_INFO 0xFB
#define CC_GET_ID 0xFA
#define CC_SET_MTA 0xF6
#define CC_UPLOAD 0xF5
#define CC_SHORT_UPLOAD 0xF4
#define CC_BUILD_CHECKSUM 0xF3
#define CC_DOWNLOAD 0xF0
#define CC_DOWNLOAD_NEXT 0xEF

#define PID_RES 0xFF
#define PID_ERR 0xFE

#define RESOURCE_CAL_PAG 0x01u
#define COMM_MODE_BASIC 0xC0u /* Intel, byte granularity, slave block mode, GET_COMM_MODE_INFO */
#define COMM_MODE_OPTIONAL_MASTER_BLOCK 0x01u
#define CHECKSUM_XCP_CRC_32 0x09u
#define ID_TYPE_ASCII 0
#define ID_TYPE_EPK 5

static uint32_t get_u32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static void put_u32(uint8_t *p, uint32_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24); }
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static float bits_to_f32(uint32_t bits) { float f; memcpy(&f, &bits, sizeof f); return f; }

size_t xcp_sizeof(void) { return sizeof(xcp_t); }

static uint64_t now_us(const xcp_t *x) { return x->bench->hal->clock_us(x->bench->hal->ctx); }

static const char HEX[] = "0123456789ABCDEF";

static void forget(xcp_t *x)
{
    memset(x->cal, 0, sizeof x->cal);
    x->dl_active = 0;
    x->mta = 0;
    x->mta_ext = 0;
}

void xcp_init(xcp_t *x, bench_t *b, int tl, uint64_t lease_us)
{
    static const char PREFIX[] = "MPTSC-";
    int i;
    memset(x, 0, sizeof *x);
    x->bench = b;
    x->transport = tl;
    x->max_cto = tl == XCP_TL_CAN ? XCP_MAX_CTO_CAN : XCP_MAX_CTO_UDP;
    x->lease_us = lease_us ? lease_us : XCP_DEFAULT_LEASE_US;
    x->state = ST_IDLE;
    memcpy(x->epk, PREFIX, sizeof PREFIX - 1);
    for (i = 0; i < 8; ++i) x->epk[sizeof PREFIX - 1 + i] = HEX[(bench_cfg.config_hash >> (28 - 4 * i)) & 0xFu];
    x->epk_len = (uint8_t)(sizeof PREFIX - 1 + 8);
    forget(x);
}

void xcp_set_udp_sender(xcp_t *x, xcp_udp_send_fn fn, void *ctx)
{
    x->udp_send = fn;
    x->udp_ctx = ctx;
}

int xcp_can_ids_ok(uint32_t base_id, uint32_t m, uint32_t s)
{
    if (m > 0x7FFu || s > 0x7FFu || m == s) return 0;
    if (m >= base_id && m < base_id + 0x20u) return 0;
    if (s >= base_id && s < base_id + 0x20u) return 0;
    return 1;
}

static int foreign_hook(void *ctx, const bench_frame_t *f) { return xcp_can_on_frame((xcp_t *)ctx, f); }

int xcp_attach_can(xcp_t *x, uint32_t master_id, uint32_t slave_id)
{
    if (!xcp_can_ids_ok(x->bench->base_id, master_id, slave_id)) return -1;
    x->can_master_id = master_id;
    x->can_slave_id = slave_id;
    x->bench->on_foreign = foreign_hook;
    x->bench->foreign_ctx = x;
    return 0;
}

/* ------------------------------------------------------------------ packets out */
static void emit(xcp_t *x, const uint8_t *pkt, size_t len)
{
    if (x->transport == XCP_TL_UDP) {
        uint8_t buf[4 + XCP_MAX_CTO_UDP];
        if (x->udp_send == NULL || len > XCP_MAX_CTO_UDP) return;
        put_u16(buf, (uint16_t)len);
        put_u16(buf + 2, x->udp_ctr++);
        memcpy(buf + 4, pkt, len);
        if (x->udp_send(x->udp_ctx, buf, len + 4) != 0) x->counters.send_errors++;
    } else {
        bench_frame_t f;
        memset(&f, 0, sizeof f);
        f.id = x->can_slave_id;
        f.len = 8; /* padded to 8 data bytes, as PROTOCOL.md frames */
        memcpy(f.data, pkt, len > 8 ? 8 : len);
        if (x->bench->hal->can_send(x->bench->hal->ctx, &f) != 0) x->counters.send_errors++;
    }
}

static void err(xcp_t *x, uint8_t code)
{
    uint8_t p[2];
    p[0] = PID_ERR;
    p[1] = code;
    x->counters.errors++;
    emit(x, p, 2);
}

static void ok(xcp_t *x)
{
    uint8_t p = PID_RES;
    emit(x, &p, 1);
}

/* ------------------------------------------------------------------ memory */
static void status_bytes(const xcp_t *x, uint8_t out[XCP_STATUS_BYTES])
{
    memset(out, 0, XCP_STATUS_BYTES);
    out[XCP_ST_STATE] = x->state;
    out[XCP_ST_OUTCOME] = x->outcome;
    out[XCP_ST_LIMIT] = x->limit;
    out[XCP_ST_LAST_ERROR] = x->last_error;
    put_u32(out + XCP_ST_N_SAMPLES, x->n_samples);
    put_u16(out + XCP_ST_BOOT, x->bench->boot_counter);
    put_u32(out + XCP_ST_RUN_GENERATION, x->run_generation);
    put_u32(out + XCP_ST_RECORD_CRC, x->record_crc);
}

/* the readable bytes of segment ext (status copied into scratch); NULL if none */
static const uint8_t *segment(const xcp_t *x, uint8_t ext, uint8_t *scratch, uint32_t *size)
{
    switch (ext) {
    case XCP_SEG_CAL: *size = XCP_CAL_BYTES; return x->cal;
    case XCP_SEG_STATUS: status_bytes(x, scratch); *size = XCP_STATUS_BYTES; return scratch;
    case XCP_SEG_RECORD: *size = EXPERIMENT_RECORD_BYTES; return experiment_record(&x->bench->exp, NULL);
    case XCP_SEG_ID: *size = x->epk_len; return (const uint8_t *)x->epk;
    default: return NULL;
    }
}

/* pointer to n readable bytes at ext:addr, NULL if outside a segment */
static const uint8_t *readable(const xcp_t *x, uint8_t ext, uint32_t addr, uint32_t n, uint8_t *scratch)
{
    uint32_t size = 0;
    const uint8_t *p = segment(x, ext, scratch, &size);
    if (p == NULL || addr > size || n > size - addr) return NULL;
    return p + addr;
}

static int param_ok(const uint8_t *cal, int off)
{
    static const double LO[5] = {0.0, 0.0, 0.0, 1e-6, 1e-6};
    static const double HI[5] = {1e30, 1e30, 1e30, 1000.0, 10.0};
    if (off == XCP_CAL_SCENARIO) return get_u32(cal + off) < (uint32_t)BCFG_N_SCEN;
    {
        double v = (double)bits_to_f32(get_u32(cal + off));
        return isfinite(v) && LO[off / 4] <= v && v <= HI[off / 4];
    }
}

static int overlaps(uint32_t a, uint32_t n, uint32_t off, uint32_t len) { return a < off + len && off < a + n; }

static void start_experiment(xcp_t *x, uint8_t *reply_err)
{
    experiment_params_t p;
    int off;
    uint32_t digest = crc32_update(0, x->cal, XCP_CAL_DIGEST_BYTES);
    if (x->state == ST_RUNNING) { x->last_error = E_BAD_STATE; *reply_err = XCP_ERR_SEQUENCE; return; }
    if (x->state == ST_FAULT) { x->last_error = E_INTERNAL; *reply_err = XCP_ERR_GENERIC; return; }
    if (get_u32(x->cal + XCP_CAL_CMD_CRC) != digest) { x->last_error = E_DIGEST_MISMATCH; *reply_err = XCP_ERR_VERIFY; return; }
    for (off = XCP_CAL_Q11; off <= XCP_CAL_SCENARIO; off += 4)
        if (!param_ok(x->cal, off)) { x->last_error = E_PARAMS_INCOMPLETE; *reply_err = XCP_ERR_OUT_OF_RANGE; return; }
    p.q11 = (double)bits_to_f32(get_u32(x->cal + XCP_CAL_Q11));
    p.q22 = (double)bits_to_f32(get_u32(x->cal + XCP_CAL_Q22));
    p.zeta = (double)bits_to_f32(get_u32(x->cal + XCP_CAL_ZETA));
    p.lambda = (double)bits_to_f32(get_u32(x->cal + XCP_CAL_LAMBDA));
    p.t_p = (double)bits_to_f32(get_u32(x->cal + XCP_CAL_TP));
    if (experiment_begin(&x->bench->exp, &p, get_u32(x->cal + XCP_CAL_SCENARIO)) != 0) {
        x->last_error = E_BAD_VALUE;
        *reply_err = XCP_ERR_OUT_OF_RANGE;
        return;
    }
    x->state = ST_RUNNING;
    x->outcome = OUT_COMPLETE;
    x->limit = LIM_NONE;
    x->last_error = E_NONE;
    x->n_samples = 0;
    x->record_crc = 0;
    x->run_generation = get_u32(x->cal + XCP_CAL_GENERATION);
    x->counters.experiments++;
}

/* the runner stopped: outcome, limit, record and its CRC into the status */
static void finish(xcp_t *x)
{
    const experiment_result_t *r = experiment_result(&x->bench->exp);
    size_t n_bytes;
    const uint8_t *rec = experiment_record(&x->bench->exp, &n_bytes);
    x->outcome = (uint8_t)r->outcome;
    x->limit = (uint8_t)r->limit;
    x->n_samples = (uint32_t)r->n_rec;
    if (r->outcome == OUT_LIMIT_ABORT) x->last_error = E_LIMIT;
    if (r->outcome == OUT_WATCHDOG_ABORT) x->last_error = E_WATCHDOG;
    if (r->record_fault) {
        x->state = ST_FAULT;
        x->outcome = OUT_FAULT;
        x->last_error = E_INTERNAL;
        return;
    }
    x->record_crc = crc32_update(0, rec, n_bytes);
    x->state = ST_UPLOADING;
}

static void run_cmd(xcp_t *x, uint8_t *reply_err)
{
    uint32_t cmd = get_u32(x->cal + XCP_CAL_CMD);
    switch (cmd) {
    case XCP_CMD_NONE: return;
    case XCP_CMD_START: start_experiment(x, reply_err); return;
    case XCP_CMD_ABORT:
        if (x->state == ST_RUNNING) {
            experiment_abort(&x->bench->exp, OUT_HOST_ABORT);
            finish(x);
        }
        return;
    case XCP_CMD_DONE:
        if (x->state == ST_UPLOADING) x->state = ST_IDLE;
        return;
    default: x->last_error = E_BAD_VALUE; *reply_err = XCP_ERR_OUT_OF_RANGE; return;
    }
}

/* write n bytes at ext:addr as one transaction; 0 or an XCP error code */
static uint8_t mem_write(xcp_t *x, uint8_t ext, uint32_t addr, const uint8_t *data, uint32_t n)
{
    uint8_t next[XCP_CAL_BYTES];
    uint8_t code = 0;
    int off;
    uint32_t size = 0;
    uint8_t scratch[XCP_STATUS_BYTES];
    if (segment(x, ext, scratch, &size) == NULL) return XCP_ERR_OUT_OF_RANGE;
    if (ext != XCP_SEG_CAL) return XCP_ERR_ACCESS_DENIED;
    if (addr > XCP_CAL_BYTES || n > XCP_CAL_BYTES - addr) return XCP_ERR_OUT_OF_RANGE;
    if (n == 0) return 0;
    if (x->state == ST_RUNNING && overlaps(addr, n, 0, XCP_CAL_CMD_CRC)) {
        x->last_error = E_BAD_STATE;
        return XCP_ERR_ACCESS_DENIED; /* the parameters of a running experiment stay */
    }
    memcpy(next, x->cal, sizeof next);
    memcpy(next + addr, data, n);
    for (off = XCP_CAL_Q11; off <= XCP_CAL_SCENARIO; off += 4)
        if (overlaps(addr, n, (uint32_t)off, 4) && !param_ok(next, off)) {
            x->last_error = E_BAD_VALUE;
            return XCP_ERR_OUT_OF_RANGE;
        }
    memcpy(x->cal, next, sizeof next);
    if (overlaps(addr, n, XCP_CAL_CMD, 4)) run_cmd(x, &code);
    return code;
}

/* ------------------------------------------------------------------ commands */
static void on_connect(xcp_t *x, uint64_t now)
{
    bench_t *b = x->bench;
    uint8_t p[8];
    if (b->owner != 0 && now < b->expires_us) { err(x, XCP_ERR_ACCESS_DENIED); return; } /* PROTOCOL.md session */
    if (x->connected && x->transport == XCP_TL_UDP && x->current_peer != x->peer) {
        x->counters.foreign_peers++;
        err(x, XCP_ERR_ACCESS_DENIED);
        return;
    }
    if (!x->connected) forget(x);
    x->connected = 1;
    x->peer = x->current_peer;
    x->expires_us = now + x->lease_us;
    b->held_elsewhere = 1;
    p[0] = PID_RES;
    p[1] = RESOURCE_CAL_PAG;
    p[2] = COMM_MODE_BASIC;
    p[3] = x->max_cto;
    put_u16(p + 4, x->max_cto); /* MAX_DTO: no DAQ yet */
    p[6] = 1;                   /* protocol layer version */
    p[7] = 1;                   /* transport layer version */
    emit(x, p, 8);
}

static void disconnect(xcp_t *x, int outcome)
{
    if (x->state == ST_RUNNING) {
        experiment_abort(&x->bench->exp, outcome);
        finish(x);
    } else {
        x->bench->hal->safe_state(x->bench->hal->ctx);
    }
    if (x->state == ST_UPLOADING) x->state = ST_IDLE;
    x->connected = 0;
    x->bench->held_elsewhere = 0;
    forget(x);
}

static void on_upload(xcp_t *x, uint8_t ext, uint32_t addr, uint32_t n)
{
    uint8_t scratch[XCP_STATUS_BYTES];
    const uint8_t *src = readable(x, ext, addr, n, scratch);
    uint8_t p[XCP_MAX_CTO_UDP];
    uint32_t sent = 0, chunk = (uint32_t)x->max_cto - 1u;
    if (src == NULL) { err(x, XCP_ERR_OUT_OF_RANGE); return; }
    /* slave block mode: as many responses as needed, each PID_RES + up to MAX_CTO-1 bytes */
    do {
        uint32_t k = n - sent < chunk ? n - sent : chunk;
        p[0] = PID_RES;
        memcpy(p + 1, src + sent, k);
        emit(x, p, k + 1);
        sent += k;
    } while (sent < n);
    x->mta = addr + n;
    x->mta_ext = ext;
}

static void on_checksum(xcp_t *x, uint32_t n)
{
    uint8_t scratch[XCP_STATUS_BYTES], p[8];
    const uint8_t *src = readable(x, x->mta_ext, x->mta, n, scratch);
    if (src == NULL || n == 0) { err(x, XCP_ERR_OUT_OF_RANGE); return; }
    memset(p, 0, sizeof p);
    p[0] = PID_RES;
    p[1] = CHECKSUM_XCP_CRC_32;
    put_u32(p + 4, crc32_update(0, src, n));
    x->mta += n;
    emit(x, p, 8);
}

static void on_get_id(xcp_t *x, uint8_t type)
{
    uint8_t p[8];
    uint32_t len = (type == ID_TYPE_EPK || type == ID_TYPE_ASCII) ? x->epk_len : 0u;
    memset(p, 0, sizeof p);
    p[0] = PID_RES;
    p[1] = 0; /* the identification is read by UPLOAD from the MTA set here */
    put_u32(p + 4, len);
    x->mta = 0;
    x->mta_ext = XCP_SEG_ID;
    emit(x, p, 8);
}

static void download_done(xcp_t *x)
{
    uint8_t code = mem_write(x, x->dl_ext, x->dl_addr, x->dl_buf, x->dl_total);
    x->dl_active = 0;
    if (code != 0) { err(x, code); return; }
    x->mta = x->dl_addr + x->dl_total;
    x->mta_ext = x->dl_ext;
    ok(x);
}

static void on_download(xcp_t *x, const uint8_t *pkt, size_t len)
{
    uint32_t n = pkt[1], room = (uint32_t)x->max_cto - 2u, k = n < room ? n : room;
    if (n == 0 || len < 2 + (size_t)k) { err(x, XCP_ERR_CMD_SYNTAX); return; }
    x->dl_active = 1;
    x->dl_addr = x->mta;
    x->dl_ext = x->mta_ext;
    x->dl_total = (uint8_t)n;
    x->dl_have = (uint8_t)k;
    memcpy(x->dl_buf, pkt + 2, k);
    if (k == n) download_done(x); /* else: DOWNLOAD_NEXT follows (master block mode, no reply yet) */
}

static void on_download_next(xcp_t *x, const uint8_t *pkt, size_t len)
{
    uint32_t remaining = pkt[1], room = (uint32_t)x->max_cto - 2u, k;
    if (!x->dl_active || remaining != (uint32_t)(x->dl_total - x->dl_have)) {
        uint8_t p[3];
        p[0] = PID_ERR;
        p[1] = XCP_ERR_SEQUENCE;
        p[2] = x->dl_active ? (uint8_t)(x->dl_total - x->dl_have) : 0; /* the count the slave expected */
        x->dl_active = 0;
        x->counters.errors++;
        emit(x, p, 3);
        return;
    }
    k = remaining < room ? remaining : room;
    if (len < 2 + (size_t)k) { x->dl_active = 0; err(x, XCP_ERR_CMD_SYNTAX); return; }
    memcpy(x->dl_buf + x->dl_have, pkt + 2, k);
    x->dl_have = (uint8_t)(x->dl_have + k);
    if (x->dl_have == x->dl_total) download_done(x);
}

void xcp_on_cto(xcp_t *x, const uint8_t *pkt, size_t len, uint64_t t_us)
{
    uint64_t now = now_us(x);
    uint8_t p[8];
    if (t_us != 0 && t_us < now) now = t_us; /* the lease is judged at arrival */
    if (len == 0) return;
    xcp_poll(x);
    if (pkt[0] == CC_CONNECT) {
        x->counters.commands++;
        on_connect(x, now);
        return;
    }
    if (!x->connected || (x->transport == XCP_TL_UDP && x->current_peer != x->peer)) {
        x->counters.ignored++; /* not connected (or not our master): no answer */
        return;
    }
    x->counters.commands++;
    x->expires_us = now + x->lease_us;
    if (x->dl_active && pkt[0] != CC_DOWNLOAD_NEXT) x->dl_active = 0; /* a block interrupted */
    switch (pkt[0]) {
    case CC_DISCONNECT:
        disconnect(x, OUT_HOST_ABORT);
        ok(x);
        return;
    case CC_GET_STATUS:
        memset(p, 0, 6);
        p[0] = PID_RES;
        emit(x, p, 6);
        return;
    case CC_SYNCH:
        err(x, XCP_ERR_CMD_SYNCH);
        return;
    case CC_GET_COMM_MODE_INFO:
        memset(p, 0, 8);
        p[0] = PID_RES;
        p[2] = COMM_MODE_OPTIONAL_MASTER_BLOCK;
        p[4] = (uint8_t)(255 / (x->max_cto - 2) + 1); /* MAX_BS: a 255-byte DOWNLOAD */
        p[5] = 0;                                     /* MIN_ST */
        p[6] = 0;                                     /* QUEUE_SIZE */
        p[7] = 0x10;                                  /* driver version 1.0 */
        emit(x, p, 8);
        return;
    case CC_GET_ID:
        if (len < 2) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        on_get_id(x, pkt[1]);
        return;
    case CC_SET_MTA:
        if (len < 8) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        x->mta_ext = pkt[3];
        x->mta = get_u32(pkt + 4);
        ok(x);
        return;
    case CC_UPLOAD:
        if (len < 2 || pkt[1] == 0) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        on_upload(x, x->mta_ext, x->mta, pkt[1]);
        return;
    case CC_SHORT_UPLOAD:
        if (len < 8 || pkt[1] == 0) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        if (pkt[1] > x->max_cto - 1) { err(x, XCP_ERR_OUT_OF_RANGE); return; }
        on_upload(x, pkt[3], get_u32(pkt + 4), pkt[1]);
        return;
    case CC_BUILD_CHECKSUM:
        if (len < 8) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        on_checksum(x, get_u32(pkt + 4));
        return;
    case CC_DOWNLOAD:
        if (len < 2) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        on_download(x, pkt, len);
        return;
    case CC_DOWNLOAD_NEXT:
        if (len < 2) { err(x, XCP_ERR_CMD_SYNTAX); return; }
        on_download_next(x, pkt, len);
        return;
    default:
        err(x, XCP_ERR_CMD_UNKNOWN);
    }
}

/* ------------------------------------------------------------------ transports */
void xcp_udp_on_datagram(xcp_t *x, const uint8_t *data, size_t len, uint64_t peer, uint64_t t_us)
{
    size_t pos = 0;
    x->current_peer = peer;
    while (len - pos >= 4) {
        size_t n = get_u16(data + pos);
        if (n == 0 || n > len - pos - 4 || n > XCP_MAX_CTO_UDP) return; /* malformed: the rest is dropped */
        xcp_on_cto(x, data + pos + 4, n, t_us);
        pos += 4 + n;
    }
}

int xcp_can_on_frame(xcp_t *x, const bench_frame_t *f)
{
    if (x->can_master_id == x->can_slave_id) return 0; /* not attached */
    if (f->flags & (BENCH_FRAME_EXT | BENCH_FRAME_RTR | BENCH_FRAME_ERR | BENCH_FRAME_FD)) return 0;
    if (f->id != x->can_master_id) return 0;
    x->current_peer = 0;
    xcp_on_cto(x, f->data, f->len, f->t_us);
    return 1;
}

/* ------------------------------------------------------------------ watchdog, samples */
void xcp_poll(xcp_t *x)
{
    if (x->connected && now_us(x) >= x->expires_us) {
        int was_running = x->state == ST_RUNNING;
        x->counters.lease_expiries++;
        disconnect(x, OUT_WATCHDOG_ABORT); /* the watchdog: safe state */
        x->last_error = was_running ? E_WATCHDOG : E_LEASE_EXPIRED;
    }
}

int xcp_running(const xcp_t *x) { return x->state == ST_RUNNING; }

int xcp_sample(xcp_t *x)
{
    if (x->state != ST_RUNNING) return x->state;
    if (experiment_sample(&x->bench->exp) != EXP_RUNNING) finish(x);
    return x->state;
}
