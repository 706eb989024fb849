/* amb_ctrl: the AMB controller, four channels (xa, xb, ya, yb). The header callers include.
 *
 * API (docs/c_api.md)
 * --------------------
 *   amb_ctrl_t ctrl;                       complete type, statically allocatable, no heap
 *   amb_ctrl_init(&ctrl);                  zero state, speed 0 (band 0), notch entry
 *                                          AMB_NOTCH_DEFAULT_INDEX (band 0's); wires the
 *                                          instance to its const tables: call it first
 *   amb_ctrl_step(&ctrl, adc, dac);        one sample of all channels, no floating point
 *   amb_ctrl_set_notch(&ctrl, index);      0 ok; AMB_ERR_RANGE: out of range, nothing changed
 *   amb_ctrl_set_speed(&ctrl, speed_rpm);  0 ok; AMB_ERR_RANGE (nothing changed) if speed_rpm < 0
 *                                          or > AMB_SPEED_MAX_RPM: selects the schedule's band
 *                                          (its notch entry and its cross gains at that speed)
 *
 * Fixed-point contract (the Python model codegen.fixedpoint is the bit-exact reference)
 * -------------------------------------------------------------------------------------
 * Integers only; every product is int32 x int32 -> int64 (one SMLAL on the Cortex-M4); no
 * signed overflow and no left shift of a negative value can occur for any input, speed or
 * call sequence (bounds chosen and checked by codegen.quantize, the formats' preconditions
 * checked below by the preprocessor).
 * Rounding, everywhere: rround(v, f) = floor((v + 2^(f-1)) / 2^f), round half up: the
 * accumulator is pre-loaded with 2^(f-1) (amb_half) and floored by amb_floor_shift (an
 * arithmetic right shift where the compiler defines one, else a uint64 computation; same
 * bits). Node range: [AMB_NODE_MIN, AMB_NODE_MAX] = [-2^30, 2^30 - 1]. satn(acc, f), the
 * high-word saturation: the accumulator's high word h is clamped to [-2^(f-2), 2^(f-2) - 1]
 * (one SSAT) and bits f..f+31 are taken, i.e. floor(acc / 2^f) exactly while that lies in the
 * node range, else a value within 2^(32-f) - 1 of the range's end it crossed (never outside).
 *
 * 1. Input: a = clamp(adc[j], AMB_ADC_MIN, AMB_ADC_MAX); x = a * 2^AMB_INPUT_SHIFT (int32).
 *    AMB_INPUT_SHIFT keeps every internal node in the node range for any full-scale input
 *    (l1 norm); a notch-switch transient may saturate.
 * 2. Notch: AMB_NOTCH_SECTIONS direct-form-1 sections in series (0 = no notch), coefficients
 *    with f = AMB_NOTCH_FRAC_BITS fraction bits (Q2.30 or a wider integer part if a section's
 *    coefficient sum needs it), b2 == b0, denominators stored negated:
 *        y = satn(2^(f-1) + b0 x + b1 x[n-1] + b0 x[n-2] + na1 y[n-1] + na2 y[n-2], f)
 *    (the rounding pre-load and the high-word saturation). The last node is the notch
 *    output e.
 * 3. Derivative node on e (e1 its previous sample; e - e1 fits in int32):
 *        w   = rround((e - e1) 2^(fw-1) + dfilt_na1 w[n-1], fw)  fw = AMB_DFILT_FRAC_BITS
 *              (the filtered half difference: kd carries the factor 2)
 *              (fw = 32: the accumulator's high word, an int32 by construction; fw = 31:
 *              saturated to int32)
 *    Steps 1-3 run for every channel before any output (a block): the outputs need the other
 *    plane's w of the same sample.
 * 4. PID and gyroscopic cross feedback, per channel j, with p, q the other plane's channels
 *    (for xa, xb: ya, yb; for ya, yb: xa, xb) and kc, kcp the cross gains in use (rate part on
 *    the derivative nodes, angle part on the notch outputs):
 *        I'  = clamp(I + ki e, +-ilim_hi 2^32)      integrator, own int64 state, frame 2^FI
 *        u   = kp e + kd w + s_j (kc (w_p - w_q) + kcp (e_p - e_q)) + floor(I' / 2^32) i_scale
 *              s_xa = s_yb = -1, s_xb = s_ya = +1     (X = kc (w_p - w_q) + kcp (e_p - e_q):
 *                                                   three SMLAL per plane, e_p - e_q an
 *                                                   int32; its two outputs add -X and +X)
 *              i_scale = 2^(F + 32 - FI)            (int64, frame 2^F; the integrator enters
 *                                                   through its high word: one SMLAL)
 *        out = rround(u, F)                         DAC counts (F >= 32: a high-word shift)
 *    with F = AMB_PID_FRAC_BITS, FI = AMB_INT_FRAC_BITS in [F + 2, F + 32]. |u| < 2^63 for
 *    any input: |kp e| + 2 |kcp e| < 2^61 (|kp| + 2 |kcp| < 2^31), |kd w| + 2 |kc w| < 2^62
 *    (|kd| + 2 |kc| < 2^31), the integrator term <= 2^60, the pre-load <= 2^59.
 *    The clamp, the anti-windup and the output saturation are tested on the common path
 *    with one unsigned range compare each; their work is on a rare branch.
 *    anti-windup: if |out| > AMB_DAC_MAX and I' moved further in that direction, I is held
 *    (I' = I) and out recomputed. out is saturated to +-AMB_DAC_MAX.
 * 5. Output: dac[j] = -out (the firmware applies the feedback sign: a positive displacement
 *    gives a negative command).
 *
 * Layout of the step (the contract fixes the values, not the order): every channel's front
 * (steps 1-3) is computed, its node histories and w stored in its state, before any output;
 * then each plane's cross term X from its two channels' e and w, and each output from its own
 * e and w and the other plane's X. The rare paths (integrator clamp, output saturation)
 * correct the accumulator by one SMLAL of a high-word difference (an int32: |ki e| < 2^60)
 * instead of recomputing it (exact: the same integer sums).
 *
 * Speed schedule: amb_schedule[k] = {speed_min_rpm, notch_index, kc_slope, kcp_slope}, band k
 * holding the whole speeds from speed_min_rpm (band 0: 0) up to the next band's minus one, the
 * last band up to AMB_SPEED_MAX_RPM. amb_ctrl_set_speed(s) selects the band of s and computes
 * its cross gains
 *        kc  = rround(kc_slope s, AMB_KC_SHIFT)      (int64 products < 2^62; frame 2^F)
 *        kcp = rround(kcp_slope s, AMB_KCP_SHIFT)
 * (proportional to speed within a band), and requests the band's notch entry; a band whose
 * entry is not in the table, or whose gains would break |kd| + 2 |kc| < 2^31 or |kp| + 2 |kcp|
 * < 2^31 for a channel, is refused like an out-of-range speed (a table codegen.quantize did not
 * make); so |kc|, |kcp| < 2^30 always and -kc, -kcp are int32.
 * amb_ctrl_set_notch overrides the band's entry until the next amb_ctrl_set_speed; the cross
 * gains stay the speed's.
 *
 * Switching: amb_ctrl_set_notch and amb_ctrl_set_speed write a pending entry (and gains);
 * amb_ctrl_step adopts them at its start (a sample boundary), so a whole step always uses one
 * entry and one pair of gains. The DF1 node histories are kept across a switch: they are past samples
 * of the cascade's signals, valid whichever coefficients follow, so the new filter continues
 * from the signal instead of restarting from zero (clearing would inject a step of the full
 * signal into the PID). Call set_notch, set_speed and step from the same context.
 */
#ifndef AMB_CTRL_H
#define AMB_CTRL_H

#define AMB_RUNTIME_ABI 3     /* layout of the generated tables this runtime reads */
#define AMB_N_CHANNELS 4      /* xa, xb, ya, yb: the order of adc[] and dac[] */
#define AMB_ERR_RANGE 1       /* returned by amb_ctrl_set_notch and amb_ctrl_set_speed for a
                                 request out of range (nothing changed) */

#include <stdint.h>
#include "amb_config.h"

#if !defined(AMB_CONFIG_ABI) || AMB_CONFIG_ABI != AMB_RUNTIME_ABI
#error "amb_config.h does not match runtime ABI 3: regenerate (make firmware)"
#endif

/* Node range of the 32-bit data (every notch section output): [-2^30, 2^30 - 1]. */
#define AMB_NODE_BITS 30
#define AMB_NODE_MAX ((INT32_C(1) << AMB_NODE_BITS) - 1)
#define AMB_NODE_MIN (-(INT32_C(1) << AMB_NODE_BITS))

/* Preconditions on amb_config.h: what the arithmetic above needs to be free of undefined
 * behaviour (shift counts in range, the scaled input an int32 in the node range, the
 * integrator's high word entering the PID frame through an int32 multiplier, tables of at
 * least one entry, speeds in int32). codegen.quantize chooses values that meet them; these
 * guards stop a hand-edited or foreign configuration from compiling into undefined behaviour.
 * The bounds on table values (coefficient sums, |kd| + 2 |kc|) are codegen.quantize's; the
 * schedule's values are also checked where they are used (amb_ctrl_set_speed). */
#if AMB_NOTCH_SECTIONS < 0 || AMB_NOTCH_SECTIONS > 4
#error "AMB_NOTCH_SECTIONS must be 0..4"
#endif
#if AMB_NOTCH_SECTIONS > 0 && (AMB_NOTCH_FRAC_BITS < 3 || AMB_NOTCH_FRAC_BITS > 31)
#error "AMB_NOTCH_FRAC_BITS must be 3..31 (the node output reads the accumulator's high word)"
#endif
#if AMB_DFILT_FRAC_BITS != 31 && AMB_DFILT_FRAC_BITS != 32
#error "AMB_DFILT_FRAC_BITS must be 31 or 32"
#endif
#if AMB_PID_FRAC_BITS < 32 || AMB_PID_FRAC_BITS > 60
#error "AMB_PID_FRAC_BITS must be 32..60 (the output is the accumulator's high word, shifted)"
#endif
#if AMB_INT_FRAC_BITS < AMB_PID_FRAC_BITS + 2 || AMB_INT_FRAC_BITS > AMB_PID_FRAC_BITS + 32
#error "AMB_INT_FRAC_BITS must be AMB_PID_FRAC_BITS + 2 .. + 32 (i_scale an int32 power of two)"
#endif
#if AMB_INPUT_SHIFT < 0 || AMB_INPUT_SHIFT > 30 || AMB_INPUT_SCALE != (1 << AMB_INPUT_SHIFT)
#error "AMB_INPUT_SCALE must be 2^AMB_INPUT_SHIFT, 0 <= AMB_INPUT_SHIFT <= 30"
#endif
#if AMB_ADC_BITS < 2 || AMB_ADC_BITS > 31 || AMB_ADC_MIN != -(1 << (AMB_ADC_BITS - 1)) || \
    AMB_ADC_MAX != (1 << (AMB_ADC_BITS - 1)) - 1
#error "AMB_ADC_MIN..AMB_ADC_MAX must be the AMB_ADC_BITS-bit two's complement range, 2..31 bits"
#endif
#if AMB_ADC_MIN * AMB_INPUT_SCALE < AMB_NODE_MIN || AMB_ADC_MAX * AMB_INPUT_SCALE > AMB_NODE_MAX
#error "the scaled ADC range AMB_ADC_MIN..AMB_ADC_MAX x AMB_INPUT_SCALE must lie in the node range"
#endif
#if AMB_DAC_BITS < 2 || AMB_DAC_BITS > 31 || AMB_DAC_MAX != (1 << (AMB_DAC_BITS - 1)) - 1
#error "AMB_DAC_MAX must be 2^(AMB_DAC_BITS - 1) - 1, AMB_DAC_BITS 2..31"
#endif
#if AMB_NOTCH_TABLE_LEN < 1 || AMB_NOTCH_DEFAULT_INDEX < 0 || \
    AMB_NOTCH_DEFAULT_INDEX >= AMB_NOTCH_TABLE_LEN
#error "AMB_NOTCH_TABLE_LEN must be >= 1 and AMB_NOTCH_DEFAULT_INDEX in 0..AMB_NOTCH_TABLE_LEN - 1"
#endif
#if AMB_SCHEDULE_LEN < 1 || AMB_SPEED_MAX_RPM < 0 || AMB_SPEED_MAX_RPM > INT32_MAX
#error "AMB_SCHEDULE_LEN must be >= 1 and AMB_SPEED_MAX_RPM (the schedule's top) 0..INT32_MAX"
#endif
#if AMB_KC_SHIFT < 1 || AMB_KC_SHIFT > 62 || AMB_KCP_SHIFT < 1 || AMB_KCP_SHIFT > 62
#error "AMB_KC_SHIFT and AMB_KCP_SHIFT must be 1..62 (kc = rround(kc_slope * speed, AMB_KC_SHIFT))"
#endif

#include "amb_biquad.h"
#include "amb_pid.h"
#include "amb_channel.h"

/* One entry of the board's notch table (const, in flash). */
typedef struct {
    uint32_t fc1_mhz;                          /* centre frequency, millihertz */
#if AMB_NOTCH_SECTIONS > 0
    amb_biquad_coef_t sec[AMB_NOTCH_SECTIONS];
#endif
} amb_notch_entry_t;

/* One band of the speed schedule (const, in flash). */
typedef struct {
    int32_t speed_min_rpm;     /* first whole rpm of the band (band 0: 0) */
    uint32_t notch_index;      /* its entry of amb_notch_table */
    int32_t kc_slope;          /* cross rate gain per rpm, frame 2^(AMB_PID_FRAC_BITS + AMB_KC_SHIFT) */
    int32_t kcp_slope;         /* cross angle gain per rpm, frame 2^(AMB_PID_FRAC_BITS +
                                  AMB_KCP_SHIFT) */
} amb_band_t;

/* Generated (amb_tables.c). */
extern const amb_notch_entry_t amb_notch_table[AMB_NOTCH_TABLE_LEN];
extern const amb_pid_coef_t amb_pid_coef[AMB_N_CHANNELS];
extern const amb_band_t amb_schedule[AMB_SCHEDULE_LEN];

typedef struct {
    amb_channel_t ch[AMB_N_CHANNELS];
    const amb_pid_coef_t *pid;         /* the PID gains, amb_pid_coef (CMSIS style: the
                                          instance points at its const coefficients) */
    const amb_notch_entry_t *active;   /* notch entry in use */
    const amb_notch_entry_t *pending;  /* requested entry, adopted at the start of the next step */
    int32_t kc;          /* cross gains in use, frame 2^AMB_PID_FRAC_BITS: rate part */
    int32_t kcp;         /* ... angle part */
    int32_t kc_pending;  /* requested cross gains, adopted with the entry */
    int32_t kcp_pending;
    int32_t speed_rpm;   /* speed of the last accepted amb_ctrl_set_speed (0 after init) */
    uint32_t band;       /* its band */
} amb_ctrl_t;

void amb_ctrl_init(amb_ctrl_t *c);
void amb_ctrl_step(amb_ctrl_t *c, const int32_t adc[AMB_N_CHANNELS],
                   int32_t dac[AMB_N_CHANNELS]);
int amb_ctrl_set_notch(amb_ctrl_t *c, uint32_t index);
int amb_ctrl_set_speed(amb_ctrl_t *c, int32_t speed_rpm);

#endif /* AMB_CTRL_H */
