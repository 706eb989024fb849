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
    const amb_pid_coef_t *pid_coef;   /* const, in flash */
    amb_pid_state_t pid;
    /* node histories of the DF1 cascade: z[k] = {v_k[n-1], v_k[n-2]}, node 0 the scaled
     * input, node k the output of section k; the output history of section k is the input
     * history of section k+1, and the last node's history gives the PID its e[n-1]. */
    int32_t z[AMB_NOTCH_SECTIONS + 1][2];
} amb_channel_t;

void amb_channel_init(amb_channel_t *ch, const amb_pid_coef_t *pid_coef);
void amb_channel_reset(amb_channel_t *ch);

/* One sample: adc count in, dac count out (feedback sign applied: positive displacement
 * gives a negative command). notch: the active entry's sections (unused without notch). */
static inline int32_t amb_channel_step(amb_channel_t *ch, const amb_biquad_coef_t *notch,
                                       int32_t adc)
{
    int32_t a = adc;
    int32_t v;
    int32_t e1;
    a = (a > AMB_ADC_MAX) ? AMB_ADC_MAX : a;
    a = (a < AMB_ADC_MIN) ? AMB_ADC_MIN : a;
    v = a * AMB_INPUT_SCALE;              /* = a * 2^AMB_INPUT_SHIFT, no overflow by design */
    /* the cascade, unrolled (AMB_NOTCH_SECTIONS <= 4, checked in amb_ctrl.h) */
#define AMB_SECTION_(k) v = amb_biquad_step(&notch[k], v, ch->z[k], ch->z[(k) + 1], \
                                            (unsigned)AMB_NOTCH_FRAC_BITS)
#if AMB_NOTCH_SECTIONS > 0
    AMB_SECTION_(0);
#else
    (void)notch;
#endif
#if AMB_NOTCH_SECTIONS > 1
    AMB_SECTION_(1);
#endif
#if AMB_NOTCH_SECTIONS > 2
    AMB_SECTION_(2);
#endif
#if AMB_NOTCH_SECTIONS > 3
    AMB_SECTION_(3);
#endif
#undef AMB_SECTION_
    e1 = ch->z[AMB_NOTCH_SECTIONS][0];
    ch->z[AMB_NOTCH_SECTIONS][1] = e1;
    ch->z[AMB_NOTCH_SECTIONS][0] = v;
    return -amb_pid_step(ch->pid_coef, &ch->pid, v, e1, (unsigned)AMB_DFILT_FRAC_BITS,
                         (unsigned)AMB_PID_FRAC_BITS, AMB_DAC_MAX);
}

#endif /* AMB_CHANNEL_H */
