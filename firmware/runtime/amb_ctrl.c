/* amb_ctrl: four channels, one notch table shared by all, the speed schedule with its cross
 * feedback, pending switches adopted at a sample boundary. */
#include "amb_ctrl.h"

void amb_ctrl_init(amb_ctrl_t *c)
{
    uint32_t j;
    for (j = 0u; j < (uint32_t)AMB_N_CHANNELS; ++j) {
        amb_channel_reset(&c->ch[j]);
    }
    c->pid = amb_pid_coef;
    c->active = &amb_notch_table[AMB_NOTCH_DEFAULT_INDEX];
    c->pending = c->active;
    c->kc = 0;                 /* = rround(kc_slope * 0, AMB_KC_SHIFT): speed 0 */
    c->kc_pending = 0;
    c->kcp = 0;
    c->kcp_pending = 0;
    c->speed_rpm = 0;
    c->band = 0u;
}

int amb_ctrl_set_notch(amb_ctrl_t *c, uint32_t index)
{
    if (index >= (uint32_t)AMB_NOTCH_TABLE_LEN) {
        return AMB_ERR_RANGE;
    }
    c->pending = &amb_notch_table[index];
    return 0;
}

/* rround(slope * speed, shift) for a whole speed in 0..INT32_MAX: |slope * speed| < 2^62, no
 * overflow. */
static int64_t amb_speed_gain(int32_t slope, int32_t speed_rpm, unsigned shift)
{
    return amb_floor_shift(amb_half(shift) + (int64_t)slope * speed_rpm, shift);
}

/* |g| <= (INT32_MAX - |k|) / 2, i.e. |k| + 2 |g| < 2^31: the gain k with its cross gain g keeps
 * the PID sum in int64 (amb_ctrl.h, step 4). */
static int amb_gain_fits(int64_t g, int32_t k)
{
    const int64_t g_abs = (g < 0) ? -g : g;
    return g_abs <= ((int64_t)INT32_MAX - (int64_t)amb_abs_u32(k)) / 2;
}

int amb_ctrl_set_speed(amb_ctrl_t *c, int32_t speed_rpm)
{
    uint32_t k = (uint32_t)AMB_SCHEDULE_LEN - 1u;
    uint32_t j;
    int64_t kc;
    int64_t kcp;
    if (speed_rpm < 0 || speed_rpm > (int32_t)AMB_SPEED_MAX_RPM) {
        return AMB_ERR_RANGE;
    }
    while (k > 0u && speed_rpm < amb_schedule[k].speed_min_rpm) {
        --k;
    }
    if (amb_schedule[k].notch_index >= (uint32_t)AMB_NOTCH_TABLE_LEN) {
        return AMB_ERR_RANGE;
    }
    kc = amb_speed_gain(amb_schedule[k].kc_slope, speed_rpm, (unsigned)AMB_KC_SHIFT);
    kcp = amb_speed_gain(amb_schedule[k].kcp_slope, speed_rpm, (unsigned)AMB_KCP_SHIFT);
    for (j = 0u; j < (uint32_t)AMB_N_CHANNELS; ++j) {
        if (!amb_gain_fits(kc, c->pid[j].kd) || !amb_gain_fits(kcp, c->pid[j].kp)) {
            return AMB_ERR_RANGE;
        }
    }
    c->pending = &amb_notch_table[amb_schedule[k].notch_index];
    c->kc_pending = (int32_t)kc;
    c->kcp_pending = (int32_t)kcp;
    c->speed_rpm = speed_rpm;
    c->band = k;
    return 0;
}

/* One channel's front, the cascade unrolled (AMB_NOTCH_SECTIONS <= 4, checked in amb_ctrl.h):
 * the notch output and the derivative node, both kept in the channel's state. */
AMB_INLINE void amb_channel_front(amb_channel_t *ch, const amb_biquad_coef_t *notch,
                                  const amb_pid_coef_t *pid_coef, int32_t adc)
{
    int32_t v = amb_channel_input(adc);
    AMB_OPAQUE(notch);      /* the entry's coefficients are loaded anew for each channel (they
                               are the same for all four; kept live instead, gcc spills them) */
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
    (void)amb_channel_dnode(ch, pid_coef, v);
}

void amb_ctrl_step(amb_ctrl_t *c, const int32_t adc[AMB_N_CHANNELS],
                   int32_t dac[AMB_N_CHANNELS])
{
    const amb_biquad_coef_t *notch;
    int32_t kc;
    int32_t kcp;
    const amb_notch_entry_t *entry = c->pending;
    const amb_pid_coef_t *pid = c->pid;
    c->active = entry;                       /* sample boundary: adopt a requested entry */
    kc = c->kc_pending;                      /* ... and the cross gains */
    kcp = c->kcp_pending;
    c->kc = kc;
    c->kcp = kcp;
#if AMB_NOTCH_SECTIONS > 0
    notch = entry->sec;
#else
    notch = (const amb_biquad_coef_t *)0;
#endif
    /* four channels, straight-line (forced inline): every state and table address is a
     * constant offset from c, the entry or the PID table (all three in registers: no literal
     * pool inside the step). First every channel's notch output and derivative node ... */
    amb_channel_front(&c->ch[0], notch, &pid[0], adc[0]);
    amb_channel_front(&c->ch[1], notch, &pid[1], adc[1]);
    amb_channel_front(&c->ch[2], notch, &pid[2], adc[2]);
    amb_channel_front(&c->ch[3], notch, &pid[3], adc[3]);
    /* ... then each plane's cross term and the outputs, each with the other plane's in
     * antiphase (last channel first: the order the Cortex-M4 build measured fastest in) */
    {
        const int64_t x_x = amb_channel_cross(&c->ch[0], &c->ch[1], kc, kcp);
        dac[3] = amb_channel_output(&c->ch[3], &pid[3], -x_x);
        dac[2] = amb_channel_output(&c->ch[2], &pid[2], x_x);
    }
    {
        const int64_t x_y = amb_channel_cross(&c->ch[2], &c->ch[3], kc, kcp);
        dac[1] = amb_channel_output(&c->ch[1], &pid[1], x_y);
        dac[0] = amb_channel_output(&c->ch[0], &pid[0], -x_y);
    }
}
