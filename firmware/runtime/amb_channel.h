/* amb_channel: one bearing channel, ADC count -> notch cascade -> PID -> DAC count.
 * Include amb_ctrl.h (it provides the generated configuration this header needs). */
#ifndef AMB_CHANNEL_H
#define AMB_CHANNEL_H

#ifndef AMB_CTRL_H
#error "include amb_ctrl.h, not amb_channel.h"
#endif

#include <stdint.h>
#include "amb_biquad.h"
#include "amb_pid.h"

typedef struct {
    amb_pid_state_t pid;
    /* node histories of the DF1 cascade: z1[k] = v_k[n-1], z2[k] = v_k[n-2], node 0 the
     * scaled input, node k the output of section k; the output history of section k is the
     * input history of section k+1, and the last node's history gives the PID its e[n-1].
     * (Two arrays, not pairs: a node's two words are never adjacent, so the compiler moves
     * them with single loads and stores, which the M4 pipelines, not LDRD/STRD.) */
    int32_t z1[AMB_NOTCH_SECTIONS + 1];
    int32_t z2[AMB_NOTCH_SECTIONS + 1];
} amb_channel_t;

void amb_channel_reset(amb_channel_t *ch);

/* A channel's step in two halves (composed in amb_ctrl.c, every channel's front before any
 * output: the cross feedback needs the other plane's notch outputs and derivative nodes of the
 * same sample):
 *   front:  x = amb_channel_input(adc); v = amb_channel_section(ch, &notch[k], k, v) for k = 0..;
 *           w = amb_channel_dnode(ch, pid_coef, v)   (the notch output e is kept as the last
 *           node's history z1[AMB_NOTCH_SECTIONS], w as the PID state w1);
 *   output: dac = amb_channel_output(ch, pid_coef, +-amb_channel_cross(p, q, kc, kcp)).
 * Feedback sign applied: a positive displacement gives a negative command. */
AMB_INLINE int32_t amb_channel_input(int32_t adc)
{
    /* clamp to [AMB_ADC_MIN, AMB_ADC_MAX] = [-2^(AMB_ADC_BITS-1), 2^(AMB_ADC_BITS-1) - 1] (one
     * SSAT), then x = a * 2^AMB_INPUT_SHIFT, no overflow (amb_ctrl.h) */
    return AMB_SSAT(adc, AMB_ADC_BITS) * AMB_INPUT_SCALE;
}

#if AMB_NOTCH_SECTIONS > 0
/* Section k of the cascade: input v (node k), returns node k + 1. */
AMB_INLINE int32_t amb_channel_section(amb_channel_t *ch, const amb_biquad_coef_t *sec,
                                       uint32_t k, int32_t v)
{
    return amb_biquad_step(sec, v, &ch->z1[k], &ch->z2[k], ch->z1[k + 1u], ch->z2[k + 1u]);
}
#endif

/* The last node e (the notch output) -> its history; returns the derivative node w. */
AMB_INLINE int32_t amb_channel_dnode(amb_channel_t *ch, const amb_pid_coef_t *pid_coef,
                                     int32_t e)
{
    const int32_t e1 = ch->z1[AMB_NOTCH_SECTIONS];
    ch->z2[AMB_NOTCH_SECTIONS] = e1;
    ch->z1[AMB_NOTCH_SECTIONS] = e;
    return amb_pid_dnode(pid_coef, &ch->pid, e, e1, (unsigned)AMB_DFILT_FRAC_BITS);
}

/* The cross term X of the plane of channels p, q (amb_pid_cross) from their states, with the
 * gains kc, kcp in use. */
AMB_INLINE int64_t amb_channel_cross(const amb_channel_t *p, const amb_channel_t *q, int32_t kc,
                                     int32_t kcp)
{
    return amb_pid_cross(kc, p->pid.w1, q->pid.w1, kcp, p->z1[AMB_NOTCH_SECTIONS],
                         q->z1[AMB_NOTCH_SECTIONS]);
}

/* The output from this sample's e and w (stored by the front) and the cross feedback s X of
 * the other plane (amb_ctrl.h, step 4: s = -1 for xa and yb, +1 for xb and ya). */
AMB_INLINE int32_t amb_channel_output(amb_channel_t *ch, const amb_pid_coef_t *pid_coef,
                                      int64_t cross)
{
    return -amb_pid_output(pid_coef, &ch->pid, ch->z1[AMB_NOTCH_SECTIONS], ch->pid.w1, cross,
                           (unsigned)AMB_PID_FRAC_BITS, (unsigned)AMB_INT_FRAC_BITS,
                           AMB_DAC_MAX);
}

#endif /* AMB_CHANNEL_H */
