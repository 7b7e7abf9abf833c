/* The controller as the replay image runs it: the exported header (`mptsc export --format
 * c-header`, generated as ctrl.h with prefix ctl: the shared unit mptsc/c/mptsc_ctrl.c, float32
 * loop and step, the float32 tables and loop constants built on the host) and one loop state.
 *
 * replay_sample is the measured function (linked inside __measured_start..__measured_end with
 * what it calls); the helpers the driver needs around it are in .text.harness, outside that
 * range, so the instruction profile holds the controller only. replay_nop has replay_sample's
 * signature and does nothing: timing K calls of each around the same restore gives the call's
 * own instructions by difference. */
#include "ctrl.h"
#include "controller.h"

static mptsc_loop_state_t g_state;

#define HARNESS __attribute__((noinline, section(".text.harness")))

HARNESS int replay_begin(void)
{
    return ctl_begin(&g_state, ctl_loop.x_op, ctl_loop.u_op);
}

HARNESS void replay_restore(const float *xhat, float u, float v_prev)
{
    int i;
    for (i = 0; i < MPTSC_PO; ++i) g_state.xhat[i] = xhat[i];
    g_state.u = u;
    g_state.v_prev = v_prev;
}

HARNESS void replay_peek(float *xhat, float *u, int *model, int *index)
{
    int i;
    for (i = 0; i < MPTSC_PO; ++i) xhat[i] = g_state.xhat[i];
    *u = g_state.u;
    *model = g_state.model;
    *index = g_state.index;
}

HARNESS float replay_nop(float y, float ref)
{
    (void)y;
    return ref;
}

HARNESS int replay_po(void)
{
    return MPTSC_PO;
}

__attribute__((noinline)) float replay_sample(float y, float ref)
{
    return ctl_sample(&g_state, y, ref);
}
