/* amb_ctrl: four channels, one notch table shared by all, pending notch switch. */
#include "amb_ctrl.h"

void amb_ctrl_init(amb_ctrl_t *c)
{
    uint32_t j;
    for (j = 0u; j < (uint32_t)AMB_N_CHANNELS; ++j) {
        amb_channel_reset(&c->ch[j]);
    }
    c->active = (uint32_t)AMB_NOTCH_DEFAULT_INDEX;
    c->pending = (uint32_t)AMB_NOTCH_DEFAULT_INDEX;
}

int amb_ctrl_set_notch(amb_ctrl_t *c, uint32_t index)
{
    if (index >= (uint32_t)AMB_NOTCH_TABLE_LEN) {
        return AMB_ERR_RANGE;
    }
    c->pending = index;
    return 0;
}

/* One channel, the cascade unrolled (AMB_NOTCH_SECTIONS <= 4, checked in amb_ctrl.h). */
AMB_INLINE int32_t amb_channel_step(amb_channel_t *ch, const amb_biquad_coef_t *notch,
                                    const amb_pid_coef_t *pid_coef, int32_t adc)
{
    int32_t v = amb_channel_input(adc);
#if AMB_NOTCH_SECTIONS > 0
    v = amb_channel_section(ch, &notch[0], 0u, v);
#else
    (void)notch;
#endif
#if AMB_NOTCH_SECTIONS > 1
    v = amb_channel_section(ch, &notch[1], 1u, v);
#endif
#if AMB_NOTCH_SECTIONS > 2
    v = amb_channel_section(ch, &notch[2], 2u, v);
#endif
#if AMB_NOTCH_SECTIONS > 3
    v = amb_channel_section(ch, &notch[3], 3u, v);
#endif
    return amb_channel_output(ch, pid_coef, v);
}

void amb_ctrl_step(amb_ctrl_t *c, const int32_t adc[AMB_N_CHANNELS],
                   int32_t dac[AMB_N_CHANNELS])
{
    const amb_biquad_coef_t *notch;
    c->active = c->pending;                  /* sample boundary: adopt a requested entry */
#if AMB_NOTCH_SECTIONS > 0
    notch = amb_notch_table[c->active].sec;
#else
    notch = (const amb_biquad_coef_t *)0;
#endif
    /* four channels, straight-line (the channel step is forced inline): every state and
     * table address is a constant offset, no loop, no pointer spills */
    dac[0] = amb_channel_step(&c->ch[0], notch, &amb_pid_coef[0], adc[0]);
    dac[1] = amb_channel_step(&c->ch[1], notch, &amb_pid_coef[1], adc[1]);
    dac[2] = amb_channel_step(&c->ch[2], notch, &amb_pid_coef[2], adc[2]);
    dac[3] = amb_channel_step(&c->ch[3], notch, &amb_pid_coef[3], adc[3]);
}
