/* Step 4's fused LSTM cell for the window kernel (cpdyn/lstm_kernel.py), one time step at a time.
 *
 * Layout (feature-major, as lstm_kernel.py): the gate pre-activations a [4H, T, N] float32 with
 * gate rows in (i, f, o, g) order, the cell states c, tanh(c) k [H, T, N] float32, the hidden
 * states h [H, T, N] in the matrix products' dtype (float32 or bf16, stored as uint16). torch's
 * eager kernels make about fifteen passes over these arrays per step and direction; each function
 * here makes one. The matrix products stay in torch (oneDNN, AMX for bf16).
 *
 * bf16 is rounded to nearest even, as torch rounds it. Built by lstm_kernel.py with the system C
 * compiler (-O3 -march=native -fopenmp); lstm_kernel.py keeps torch's eager kernels as the
 * reference (tests/test_models.py checks the two against each other and against nn.LSTM).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

static inline float bf16_to_float(uint16_t v) {
    uint32_t u = (uint32_t)v << 16;
    float f;
    memcpy(&f, &u, 4);
    return f;
}

static inline uint16_t float_to_bf16(float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    u += 0x7FFFu + ((u >> 16) & 1u);
    return (uint16_t)(u >> 16);
}

static inline float sigmoid(float x) { return 1.0f / (1.0f + expf(-x)); }

/* One forward loop over n for gate row j: LOAD(q) is gate q's pre-activation without its bias
 * (input projection plus recurrent product), STORE_H stores h. */
#define FORWARD_LOOP(LOAD, STORE_H)                                                                   \
    _Pragma("omp simd") for (long n = 0; n < N; n++) {                                               \
        float i = sigmoid(LOAD(0) + bi), f = sigmoid(LOAD(1) + bf), o = sigmoid(LOAD(2) + bo);       \
        float g = tanhf(LOAD(3) + bg);                                                                \
        float cc = i * g + (cp ? f * cp[n] : 0.0f);                                                   \
        float kk = tanhf(cc), hh = o * kk;                                                            \
        ai[n] = i; af[n] = f; ao[n] = o; ag[n] = g; cj[n] = cc; kj[n] = kk;                           \
        STORE_H;                                                                                      \
    }
#define X_F32(q) xf[(q * H + j) * row + off + n]
#define X_BF16(q) bf16_to_float(xb[(q * H + j) * row + off + n])
#define XR_F32(q) (X_F32(q) + rf[(q * H + j) * N + n])
#define XR_BF16(q) (X_BF16(q) + bf16_to_float(rb[(q * H + j) * N + n]))
#define H_F32 hf[n] = hh
#define H_BF16 hb[n] = float_to_bf16(hh)

/* Forward step t: from the input projections x[:, t] (W_ih x_t [4H, T, N], in the products'
 * dtype), the bias b_ih + b_hh [4H] and, when t > 0, the recurrent product rec = W_hh h_{t-1}
 * [4H, N] (the same dtype as x), writes the gate activations a[:, t] (float32 [4H, T, N]), c[:, t],
 * k[:, t] = tanh(c) and h = o * k in h's dtype, row j of h at h + j * h_row + h_off (h[:, t] of
 * [H, T, N], or a float32 [H, N] for the last step). c_0 = 0: at t = 0 there is no forget term. */
void cpdyn_lstm_forward_step(const void *x, int x_bf16, const float *bias, const void *rec, float *a, float *c, float *k,
                             void *h, int h_bf16, long h_row, long h_off, long H, long T, long N, long t, int threads) {
    const long row = T * N, off = t * N;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (long j = 0; j < H; j++) {
        float *restrict ai = a + j * row + off, *restrict af = a + (H + j) * row + off;
        float *restrict ao = a + (2 * H + j) * row + off, *restrict ag = a + (3 * H + j) * row + off;
        float *restrict cj = c + j * row + off, *restrict kj = k + j * row + off;
        const float *restrict cp = t > 0 ? cj - N : NULL;
        const float bi = bias[j], bf = bias[H + j], bo = bias[2 * H + j], bg = bias[3 * H + j];
        const float *restrict xf = (const float *)x, *restrict rf = (const float *)rec;
        const uint16_t *restrict xb = (const uint16_t *)x, *restrict rb = (const uint16_t *)rec;
        float *restrict hf = (float *)h + j * h_row + h_off;
        uint16_t *restrict hb = (uint16_t *)h + j * h_row + h_off;
        if (x_bf16) {
            if (!rec && h_bf16) { FORWARD_LOOP(X_BF16, H_BF16) }
            else if (!rec) { FORWARD_LOOP(X_BF16, H_F32) }
            else if (h_bf16) { FORWARD_LOOP(XR_BF16, H_BF16) }
            else { FORWARD_LOOP(XR_BF16, H_F32) }
        } else {
            if (!rec && h_bf16) { FORWARD_LOOP(X_F32, H_BF16) }
            else if (!rec) { FORWARD_LOOP(X_F32, H_F32) }
            else if (h_bf16) { FORWARD_LOOP(XR_F32, H_BF16) }
            else { FORWARD_LOOP(XR_F32, H_F32) }
        }
    }
}

/* Backward step t, given the activations of the forward pass: from dh (the gradient of h_t
 * [H, N], float32 or bf16) and dc (the cell-state gradient carried from step t+1 [H, N], zeros at
 * the last step; replaced by the one carried to step t-1) writes the pre-activation gradients
 * da[:, t] (float32 or bf16, [4H, T, N]) and adds their sums over the step to db [4H]. c_0 = 0:
 * at t = 0 the forget gate gets no gradient. */
void cpdyn_lstm_backward_step(const float *a, const float *c, const float *k, const void *dh, int dh_bf16, float *dc,
                              void *da, int da_bf16, float *db, long H, long T, long N, long t, int threads) {
    const long row = T * N, off = t * N;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (long j = 0; j < H; j++) {
        const float *ai = a + j * row + off, *af = a + (H + j) * row + off, *ao = a + (2 * H + j) * row + off,
                    *ag = a + (3 * H + j) * row + off;
        const float *kj = k + j * row + off, *cp = t > 0 ? c + j * row + off - N : NULL;
        const float *dhf = dh_bf16 ? NULL : (const float *)dh + j * N;
        const uint16_t *dhb = dh_bf16 ? (const uint16_t *)dh + j * N : NULL;
        float *dcj = dc + j * N;
        float *df[4] = {NULL, NULL, NULL, NULL};
        uint16_t *dbf[4] = {NULL, NULL, NULL, NULL};
        for (int q = 0; q < 4; q++) {
            if (da_bf16) dbf[q] = (uint16_t *)da + (q * H + j) * row + off;
            else df[q] = (float *)da + (q * H + j) * row + off;
        }
        float si = 0, sf = 0, so = 0, sg = 0;
#pragma omp simd reduction(+ : si, sf, so, sg)
        for (long n = 0; n < N; n++) {
            float i = ai[n], f = af[n], o = ao[n], g = ag[n], kk = kj[n];
            float d = dhb ? bf16_to_float(dhb[n]) : dhf[n];
            float dct = d * o * (1.0f - kk * kk) + dcj[n];
            float gi = dct * g * i * (1.0f - i);
            float gf = cp ? dct * cp[n] * f * (1.0f - f) : 0.0f;
            float go = d * kk * o * (1.0f - o);
            float gg = dct * i * (1.0f - g * g);
            dcj[n] = dct * f;
            si += gi; sf += gf; so += go; sg += gg;
            if (da_bf16) {
                dbf[0][n] = float_to_bf16(gi); dbf[1][n] = float_to_bf16(gf); dbf[2][n] = float_to_bf16(go); dbf[3][n] = float_to_bf16(gg);
            } else {
                df[0][n] = gi; df[1][n] = gf; df[2][n] = go; df[3][n] = gg;
            }
        }
        db[j] += si; db[H + j] += sf; db[2 * H + j] += so; db[3 * H + j] += sg;
    }
}
