/* amb_pid: the PID of one channel in integers (contract in amb_ctrl.h). */
#ifndef AMB_PID_H
#define AMB_PID_H

#include <stdint.h>
#include "amb_biquad.h"

/* Gains in the PID frame (DAC counts * 2^frac per data LSB), see amb_ctrl.h. */
typedef struct {
    int32_t kp;        /* proportional, frame 2^AMB_PID_FRAC_BITS */
    int32_t kd;        /* derivative (applied to the filtered difference w) */
    int32_t ki;        /* integral increment per sample, frame 2^AMB_INT_FRAC_BITS */
    int32_t dfilt_na1; /* derivative-filter pole, -d_a1 * 2^AMB_DFILT_FRAC_BITS */
    int64_t ilim;      /* integrator clamp, frame 2^AMB_INT_FRAC_BITS */
} amb_pid_coef_t;

typedef struct {
    int64_t integ;     /* integrator: its own wide state */
    int32_t w1;        /* derivative-filter node, previous sample */
} amb_pid_state_t;

void amb_pid_reset(amb_pid_state_t *s);

/* One sample. e: notch output, e1: its previous sample. Returns the PID output in DAC
 * counts with the controller's positive sign, saturated to +-umax. fw, fp, fi: fraction bits
 * of the derivative filter, the PID frame and the integrator frame (fi >= fp, fp >= 1). */
static inline int32_t amb_pid_step(const amb_pid_coef_t *p, amb_pid_state_t *s, int32_t e,
                                   int32_t e1, unsigned fw, unsigned fp, unsigned fi,
                                   int32_t umax)
{
    const int64_t de = (int64_t)e - (int64_t)e1;
    const int32_t w = amb_sat32(amb_rround(de * (INT64_C(1) << fw) + (int64_t)p->dfilt_na1 * s->w1,
                                           fw));
    const int64_t pd = (int64_t)p->kp * e + (int64_t)p->kd * w;
    const int64_t i_old = s->integ;
    int64_t i_new = i_old + (int64_t)p->ki * e;
    int64_t out;
    if (i_new > p->ilim) {
        i_new = p->ilim;
    } else if (i_new < -p->ilim) {
        i_new = -p->ilim;
    }
    out = amb_rround(pd + ((fi > fp) ? amb_rround(i_new, fi - fp) : i_new), fp);
    /* anti-windup: no integration further into output saturation */
    if ((out > (int64_t)umax && i_new > i_old) || (out < -(int64_t)umax && i_new < i_old)) {
        i_new = i_old;
        out = amb_rround(pd + ((fi > fp) ? amb_rround(i_new, fi - fp) : i_new), fp);
    }
    s->integ = i_new;
    s->w1 = w;
    if (out > (int64_t)umax) {
        return umax;
    }
    if (out < -(int64_t)umax) {
        return -umax;
    }
    return (int32_t)out;
}

#endif /* AMB_PID_H */
