/* sil_loop.h - software-in-the-loop: the compiled firmware (amb_ctrl.h, interfaces.md section 4)
 * in closed loop with the exact sampled-data rig plant (hil/plant_step.py).
 *
 * One call runs n_steps samples. Per sample k (interfaces.md section 2):
 *   y[k]    = C z[k]                                  sensor displacement (m)
 *   adc[k]  = clamp(floor((y[k] + noise[k]) / adc_m_per_lsb + 0.5), adc_min, adc_max)
 *   amb_ctrl_step(ctrl, adc[k], dac[k])               the firmware, once per sample
 *   v[k]    = dac[k] * dac_A_per_lsb + u[k]           command + excitation at the current command (A)
 *   z[k+1]  = A z[k] + G0 v[k-N] + G1 v[k-N-1] + Gf f[k]
 * A is tridiagonal with 1x1 / 2x2 blocks (real modal form) or dense. Past commands live in a
 * ring buffer (hist_len = N, or N + 1 with a fractional delay).
 */
#ifndef SIL_LOOP_H
#define SIL_LOOP_H

#include <stdint.h>
#include "amb_ctrl.h"

#define SIL_ABI 1

typedef struct {
    int32_t n;              /* physical states */
    int32_t dense;          /* 1: a_dense (n*n, row-major) holds A; 0: a_lo/a_d/a_up */
    int32_t delay_n;        /* N */
    int32_t has_g1;         /* 1 when the delay has a fractional part */
    int32_t adc_min, adc_max;
    double adc_m_per_lsb;
    double dac_A_per_lsb;
    const double *a_dense;
    const double *a_lo;     /* a_lo[i] = A[i][i-1] */
    const double *a_d;      /* a_d[i]  = A[i][i]   */
    const double *a_up;     /* a_up[i] = A[i][i+1] */
    const double *g0;       /* n x 4 */
    const double *g1;       /* n x 4 */
    const double *gf;       /* n x 4 */
    const double *c;        /* 4 x n */
} sil_plant_t;

typedef struct {
    double *z;              /* n, stepping coordinates */
    double *hist;           /* hist_len x 4 past commands (A) */
    double *work;           /* n scratch */
    int32_t hist_len;
    int32_t hist_pos;       /* next slot to write */
} sil_state_t;

/* Returns the number of steps run (n_steps), or -(k+1) if the plant state became non-finite
 * at step k. Any of u, noise, force, y_out, adc_out, dac_out may be NULL. */
int64_t sil_run(amb_ctrl_t *ctrl, const sil_plant_t *p, sil_state_t *s, int64_t n_steps,
                const double *u, const double *noise, const double *force,
                double *y_out, int32_t *adc_out, int32_t *dac_out);

uint32_t sil_abi(void);
uint32_t sil_ctrl_size(void);
uint32_t sil_plant_size(void);
uint32_t sil_state_size(void);

#endif
