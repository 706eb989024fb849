/* amb_ctrl: the AMB controller, four channels (xa, xb, ya, yb). The header callers include.
 *
 * API (docs/c_api.md)
 * --------------------
 *   amb_ctrl_t ctrl;                       complete type, statically allocatable, no heap
 *   amb_ctrl_init(&ctrl);                  zero state, notch entry AMB_NOTCH_DEFAULT_INDEX
 *   amb_ctrl_step(&ctrl, adc, dac);        one sample of all channels, no floating point
 *   amb_ctrl_set_notch(&ctrl, index);      0 ok; AMB_ERR_RANGE: out of range, nothing changed
 *
 * Fixed-point contract (the Python model codegen.fixedpoint is the bit-exact reference)
 * -------------------------------------------------------------------------------------
 * Integers only; every product is int32 x int32 -> int64 (one SMLAL on the Cortex-M4); no
 * signed overflow and no left shift of a negative value can occur for any input (bounds
 * chosen and checked by codegen.quantize).
 * Rounding, everywhere: rround(v, f) = floor((v + 2^(f-1)) / 2^f), round half up: the
 * accumulator is pre-loaded with 2^(f-1) (amb_half) and floored by amb_floor_shift (an
 * arithmetic right shift where the compiler defines one, else a uint64 computation; same
 * bits). satn: saturation to the node range [AMB_NODE_MIN, AMB_NODE_MAX] = [-2^30, 2^30 - 1].
 *
 * 1. Input: a = clamp(adc[j], AMB_ADC_MIN, AMB_ADC_MAX); x = a * 2^AMB_INPUT_SHIFT (int32).
 *    AMB_INPUT_SHIFT keeps every internal node in the node range for any full-scale input
 *    (l1 norm); a notch-switch transient may saturate.
 * 2. Notch: AMB_NOTCH_SECTIONS direct-form-1 sections in series (0 = no notch), coefficients
 *    with f = AMB_NOTCH_FRAC_BITS fraction bits (Q2.30 or a wider integer part if a section's
 *    coefficient sum needs it), b2 == b0, denominators stored negated:
 *        y = satn(rround(b0 x + b1 x[n-1] + b0 x[n-2] + na1 y[n-1] + na2 y[n-2], f)),
 *    the range test on the accumulator's high word.
 * 3. PID on the notch output e (e1 its previous sample; e - e1 fits in int32):
 *        w   = rround((e - e1) 2^(fw-1) + dfilt_na1 w[n-1], fw)  fw = AMB_DFILT_FRAC_BITS
 *              (the filtered half difference: kd carries the factor 2)
 *              (fw = 32: the accumulator's high word, an int32 by construction; fw = 31:
 *              saturated to int32)
 *        I'  = clamp(I + ki e, +-ilim_hi 2^32)      integrator, own int64 state, frame 2^FI
 *        u   = kp e + kd w + floor(I' / 2^32) i_scale,  i_scale = 2^(F + 32 - FI)
 *                                                   (int64, frame 2^F; the integrator enters
 *                                                   through its high word: one SMLAL)
 *        out = rround(u, F)                         DAC counts (F >= 32: a high-word shift)
 *    with F = AMB_PID_FRAC_BITS, FI = AMB_INT_FRAC_BITS in [F + 2, F + 32].
 *    The clamp, the anti-windup and the output saturation are tested on the common path
 *    with one unsigned range compare each; their work is on a rare branch.
 *    anti-windup: if |out| > AMB_DAC_MAX and I' moved further in that direction, I is held
 *    (I' = I) and out recomputed. out is saturated to +-AMB_DAC_MAX.
 * 4. Output: dac[j] = -out (the firmware applies the feedback sign: a positive displacement
 *    gives a negative command).
 *
 * Notch switching: amb_ctrl_set_notch writes a pending index; amb_ctrl_step adopts it at
 * its start (a sample boundary), so a whole step always uses one entry. The DF1 node
 * histories are kept across a switch: they are past samples of the cascade's signals, valid
 * whichever coefficients follow, so the new filter continues from the signal instead of
 * restarting from zero (clearing would inject a step of the full signal into the PID).
 * Call set_notch and step from the same context, or where a 32-bit store is atomic.
 */
#ifndef AMB_CTRL_H
#define AMB_CTRL_H

#define AMB_RUNTIME_ABI 2     /* layout of the generated tables this runtime reads */
#define AMB_N_CHANNELS 4      /* xa, xb, ya, yb: the order of adc[] and dac[] */
#define AMB_ERR_RANGE 1       /* returned by amb_ctrl_set_notch for an index out of range */

#include <stdint.h>
#include "amb_config.h"

#if !defined(AMB_CONFIG_ABI) || AMB_CONFIG_ABI != AMB_RUNTIME_ABI
#error "amb_config.h does not match runtime ABI 2: regenerate (make firmware)"
#endif
#if AMB_NOTCH_SECTIONS < 0 || AMB_NOTCH_SECTIONS > 4
#error "AMB_NOTCH_SECTIONS must be 0..4"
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

/* Generated (amb_tables.c). */
extern const amb_notch_entry_t amb_notch_table[AMB_NOTCH_TABLE_LEN];
extern const amb_pid_coef_t amb_pid_coef[AMB_N_CHANNELS];

typedef struct {
    amb_channel_t ch[AMB_N_CHANNELS];
    uint32_t active;    /* notch entry in use */
    uint32_t pending;   /* requested entry, adopted at the start of the next step */
} amb_ctrl_t;

void amb_ctrl_init(amb_ctrl_t *c);
void amb_ctrl_step(amb_ctrl_t *c, const int32_t adc[AMB_N_CHANNELS],
                   int32_t dac[AMB_N_CHANNELS]);
int amb_ctrl_set_notch(amb_ctrl_t *c, uint32_t index);

#endif /* AMB_CTRL_H */
