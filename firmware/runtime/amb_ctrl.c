/* amb_ctrl: four channels, one notch table shared by all, pending notch switch. */
#include "amb_ctrl.h"

void amb_ctrl_init(amb_ctrl_t *c)
{
    uint32_t j;
    for (j = 0u; j < (uint32_t)AMB_N_CHANNELS; ++j) {
        amb_channel_init(&c->ch[j], &amb_pid_coef[j]);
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
    {
        uint32_t j;
        for (j = 0u; j < (uint32_t)AMB_N_CHANNELS; ++j) {
            dac[j] = amb_channel_step(&c->ch[j], notch, adc[j]);
        }
    }
}
