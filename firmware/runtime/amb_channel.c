/* amb_channel: wiring and reset (the step is inline in amb_channel.h). */
#include "amb_ctrl.h"

void amb_channel_reset(amb_channel_t *ch)
{
    amb_biquad_reset(ch->z, (uint32_t)AMB_NOTCH_SECTIONS + 1u);
    amb_pid_reset(&ch->pid);
}

void amb_channel_init(amb_channel_t *ch, const amb_pid_coef_t *pid_coef)
{
    ch->pid_coef = pid_coef;
    amb_channel_reset(ch);
}
