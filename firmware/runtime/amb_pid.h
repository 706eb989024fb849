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
    int32_t ilim_hi;   /* integrator clamp / 2^32 (the clamp is ilim_hi * 2^32) */
    int32_t i_scale;   /* 2^(AMB_PID_FRAC_BITS + 32 - AMB_INT_FRAC_BITS): the integrator's high
                          word into the PID frame (a multiplier, so that it is one SMLAL) */
} amb_pid_coef_t;

typedef struct {
    int64_t integ;     /* integrator: its own wide state, frame 2^AMB_INT_FRAC_BITS */
    int32_t w1;        /* derivative-filter node, previous sample */
} amb_pid_state_t;

void amb_pid_reset(amb_pid_state_t *s);

/* High word of an int64 (floor(v / 2^32), always an int32), from its bits: no shift of a
 * negative value. */
static inline int32_t amb_hi32(int64_t v)
{
    return amb_s32((uint32_t)((uint64_t)v >> 32));
}

/* One sample. e: notch output, e1: its previous sample (both in the node range, so e - e1
 * cannot overflow). Returns the PID output in DAC counts with the controller's positive sign,
 * saturated to +-umax. fw in {31, 32}, fp >= 32: fraction bits of the derivative filter and of
 * the PID frame; the integrator frame fi (fp + 2 <= fi <= fp + 32) enters through
 * p->i_scale (all checked by codegen.quantize). */
static inline int32_t amb_pid_step(const amb_pid_coef_t *p, amb_pid_state_t *s, int32_t e,
                                   int32_t e1, unsigned fw, unsigned fp, int32_t umax)
{
    const int64_t wacc = amb_half(fw) + (int64_t)(e - e1) * amb_half(fw)
                         + (int64_t)p->dfilt_na1 * s->w1;
    /* fw = 32: the high word, an int32 by construction; fw = 31: saturated */
    const int32_t w = (fw >= 32u) ? amb_hi32(wacc) : amb_sat32(amb_floor_shift(wacc, fw));
    const int64_t pd = amb_half(fp) + (int64_t)p->kp * e + (int64_t)p->kd * w;
    const int64_t i_old = s->integ;
    int64_t i_new = i_old + (int64_t)p->ki * e;
    int32_t ihi = amb_hi32(i_new);
    int64_t u = pd + (int64_t)ihi * p->i_scale;
    int32_t out;
    /* clamp to +-ilim_hi 2^32: in range iff the high word is in [-ilim_hi, ilim_hi) */
    if (AMB_UNLIKELY((uint32_t)ihi + (uint32_t)p->ilim_hi >= 2u * (uint32_t)p->ilim_hi)) {
        ihi = (ihi >= 0) ? p->ilim_hi : -p->ilim_hi;
        i_new = (int64_t)ihi * (INT64_C(1) << 32);
        u = pd + (int64_t)ihi * p->i_scale;
    }
    out = (int32_t)amb_floor_shift(u, fp);
    if (AMB_UNLIKELY((uint32_t)out + (uint32_t)umax > 2u * (uint32_t)umax)) {   /* |out| > umax */
        /* anti-windup: no integration further into output saturation */
        if ((out > 0 && i_new > i_old) || (out < 0 && i_new < i_old)) {
            i_new = i_old;
            out = (int32_t)amb_floor_shift(pd + (int64_t)amb_hi32(i_old) * p->i_scale, fp);
        }
        out = (out > umax) ? umax : ((out < -umax) ? -umax : out);
    }
    s->integ = i_new;
    s->w1 = w;
    return out;
}

#endif /* AMB_PID_H */
