/* The replay driver's view of the controller (controller.c): one loop state behind functions. */
#ifndef REPLAY_CONTROLLER_H
#define REPLAY_CONTROLLER_H

/* the loop started at its operating point (the candidate set at rest); 0, or -1 if the
 * constants do not fit the unit */
int replay_begin(void);
/* the loop state put to estimate xhat (replay_po() floats), input u, previous choice v_prev */
void replay_restore(const float *xhat, float u, float v_prev);
/* the state after a sample: estimate, input, local model and candidate chosen */
void replay_peek(float *xhat, float *u, int *model, int *index);
/* one loop sample (measured y [%], reference ref [%]): the input to apply [%] */
float replay_sample(float y, float ref);
/* replay_sample's signature, doing nothing (the call overhead) */
float replay_nop(float y, float ref);
/* observer states of the build (MPTSC_PO) */
int replay_po(void);

#endif
