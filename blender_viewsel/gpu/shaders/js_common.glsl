// SPDX-License-Identifier: GPL-3.0-or-later
// The per-atom term of the Jensen-Shannon divergence, shared by every GL backend.

// One atom's share of the Jensen-Shannon divergence in bits: p log2(2p / (p + q)) + q log2(2q / (p + q)).
// NOTE: this form (not 2H(m) - H(p) - H(q) term by term) has no cancellation, so float32 holds 1e-7 per term.
float js_term(float p, float q)
{
    float s = p + q;
    float t = 0.0;
    if (p > 0.0) {
        t += p * log2(2.0 * p / s);
    }
    if (q > 0.0) {
        t += q * log2(2.0 * q / s);
    }
    return t;
}
