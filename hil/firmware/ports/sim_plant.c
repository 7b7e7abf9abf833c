/* The sim port's plant (see sim_plant.h). */
#include <math.h>
#include <string.h>

#include "sim_plant.h"

static double uniform(sim_plant_t *p)
{
    /* xorshift64*, 53-bit mantissa in (0, 1) */
    uint64_t x = p->rng;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    p->rng = x;
    return ((double)((x * 2685821657736338717ull) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

static double gauss(sim_plant_t *p)
{
    double u1, u2, r;
    if (p->has_spare) { p->has_spare = 0; return p->spare; }
    u1 = uniform(p);
    u2 = uniform(p);
    r = sqrt(-2.0 * log(u1));
    p->spare = r * sin(6.283185307179586 * u2);
    p->has_spare = 1;
    return r * cos(6.283185307179586 * u2);
}

int sim_plant_init(sim_plant_t *p, double noise_std, uint64_t seed)
{
    memset(p, 0, sizeof *p);
    p->noise_std = noise_std > 0.0 ? noise_std : 0.0;
    p->rng = seed ? seed : 0x9E3779B97F4A7C15ull;
    p->y = bench_cfg.loop.x_op;
    return mptsc_zoh(BCFG_PM, &bench_cfg.model_A[0][0], bench_cfg.model_B, bench_cfg.loop.dt, &p->Phi[0][0], p->Gamma);
}

int sim_plant_begin(void *ctx, double start, double *u_hold)
{
    sim_plant_t *p = (sim_plant_t *)ctx;
    double d = start - bench_cfg.loop.x_op;
    int i;
    /* at rest at start: the model equilibrium (model 0's target direction holds x per unit x1 first) */
    for (i = 0; i < BCFG_PM; ++i) p->s[i] = d * bench_cfg.loop.target[0][i];
    p->safe = 0;
    p->y = bench_cfg.loop.x_op + p->s[0];
    *u_hold = bench_cfg.loop.u_op + bench_cfg.u_ss_gain * d;
    return 0;
}

double sim_plant_position(void *ctx) { return ((sim_plant_t *)ctx)->y; }
double sim_plant_current(void *ctx) { (void)ctx; return 0.0; }

void sim_plant_write(void *ctx, double u)
{
    sim_plant_t *p = (sim_plant_t *)ctx;
    double next[BCFG_PM], du = (p->safe ? 0.0 : u) - bench_cfg.loop.u_op;
    int i, k;
    for (i = 0; i < BCFG_PM; ++i) {
        double s = p->Gamma[i] * du;
        for (k = 0; k < BCFG_PM; ++k) s += p->Phi[i][k] * p->s[k];
        next[i] = s;
    }
    for (i = 0; i < BCFG_PM; ++i) p->s[i] = next[i];
    p->y = bench_cfg.loop.x_op + p->s[0];
    if (p->noise_std > 0.0) p->y += p->noise_std * gauss(p);
}

void sim_plant_safe(void *ctx) { ((sim_plant_t *)ctx)->safe = 1; }

void sim_plant_hal(bench_hal_t *hal, sim_plant_t *p)
{
    hal->ctx = p;
    hal->plant_begin = sim_plant_begin;
    hal->read_position = sim_plant_position;
    hal->read_current = sim_plant_current;
    hal->write_input = sim_plant_write;
    hal->safe_state = sim_plant_safe;
}

size_t sim_plant_sizeof(void) { return sizeof(sim_plant_t); }
