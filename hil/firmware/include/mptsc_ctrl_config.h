/* The C bench's build configuration of the shared controller unit (mptsc/c/mptsc_ctrl.h):
 * its dimensions are the generated BCFG_* ones; the loop runs in double, the step in float32
 * (STEP=double / -DMPTSC_STEP_DOUBLE: double, the Python loop's bits). */
#ifndef MPTSC_CTRL_CONFIG_H
#define MPTSC_CTRL_CONFIG_H

#include "bench_config.h"

#define MPTSC_PC BCFG_PC
#define MPTSC_PO BCFG_PO
#define MPTSC_NP BCFG_NP
#define MPTSC_NU BCFG_NU
#define MPTSC_M BCFG_M
#ifdef BCFG_N_MODELS
#define MPTSC_N_MODELS BCFG_N_MODELS
#else
#define MPTSC_N_MODELS 1
#endif

#endif
