"""The C the generated firmware carries for exact wide intermediates: a 128-bit two's complement
pair and the helpers :mod:`deltaservo.dsp.cgen`'s expressions call (portable C99, ``static inline``
so an unused one costs nothing and warns nowhere)."""

__all__ = ["RUNTIME"]

#: the ds_i128 type and the helpers the emitted expressions call (portable C99, static)
RUNTIME = r"""
/* 128-bit two's complement (value = (int64)hi * 2^64 + lo) for the exact intermediates the model
 * keeps (a 32-bit coefficient times a 64-bit accumulator). All arithmetic on uint64_t: defined. */
typedef struct { uint64_t hi; uint64_t lo; } ds_i128;

/* the int64_t with bit pattern u, without an implementation-defined conversion */
static inline int64_t ds_u2s(uint64_t u) {
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(~u) - 1;
}
static inline ds_i128 ds_make(uint64_t hi, uint64_t lo) { ds_i128 r; r.hi = hi; r.lo = lo; return r; }
static inline ds_i128 ds_from64(int64_t x) { return ds_make(x < 0 ? UINT64_MAX : 0u, (uint64_t)x); }
static inline int64_t ds_to64(ds_i128 x) { return ds_u2s(x.lo); }  /* the generator proved the range */
static inline ds_i128 ds_add(ds_i128 a, ds_i128 b) {
    uint64_t lo = a.lo + b.lo;
    return ds_make(a.hi + b.hi + (lo < a.lo ? 1u : 0u), lo);
}
static inline ds_i128 ds_neg(ds_i128 a) {
    uint64_t lo = ~a.lo + 1u;
    return ds_make(~a.hi + (lo == 0u ? 1u : 0u), lo);
}
static inline ds_i128 ds_sub(ds_i128 a, ds_i128 b) { return ds_add(a, ds_neg(b)); }
static inline int ds_cmp(ds_i128 a, ds_i128 b) {  /* -1, 0, 1 */
    uint64_t ah = a.hi ^ UINT64_C(0x8000000000000000), bh = b.hi ^ UINT64_C(0x8000000000000000);
    if (ah != bh) return ah < bh ? -1 : 1;
    return a.lo < b.lo ? -1 : (a.lo > b.lo ? 1 : 0);
}
static inline ds_i128 ds_mulw(ds_i128 a, ds_i128 b) {
    /* a * b modulo 2^128: the exact product, which the generator proved fits 128 bits */
    uint64_t a0 = a.lo & 0xFFFFFFFFu, a1 = a.lo >> 32, b0 = b.lo & 0xFFFFFFFFu, b1 = b.lo >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xFFFFFFFFu) + (p10 & 0xFFFFFFFFu);
    uint64_t hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32) + a.hi * b.lo + a.lo * b.hi;
    return ds_make(hi, (mid << 32) | (p00 & 0xFFFFFFFFu));
}
static inline ds_i128 ds_mul(int64_t a, int64_t b) { return ds_mulw(ds_from64(a), ds_from64(b)); }
static inline ds_i128 ds_asr(ds_i128 a, unsigned n) {  /* floor(a / 2^n), 0 < n < 128 */
    uint64_t fill = (a.hi >> 63) ? UINT64_MAX : 0u;
    if (n >= 64u) {
        n -= 64u;
        return ds_make(fill, n ? (a.hi >> n) | (fill << (64u - n)) : a.hi);
    }
    return ds_make((a.hi >> n) | (fill << (63u - n) << 1), (a.lo >> n) | (a.hi << (64u - n)));
}
static inline ds_i128 ds_shl(ds_i128 a, unsigned n) {  /* a * 2^n, 0 < n < 128, in range */
    if (n >= 64u) return ds_make(a.lo << (n - 64u), 0u);
    return ds_make((a.hi << n) | (a.lo >> (64u - n)), a.lo << n);
}
static inline int64_t ds_asr64(int64_t x, unsigned n) {  /* floor(x / 2^n): no shift of a negative value */
    return x >= 0 ? x >> n : ~(~x >> n);
}
/* leading zeros of x != 0 (portable: no builtin) */
static inline uint32_t ds_nlz32(uint32_t x) {
    uint32_t n = 0u;
    if (x <= 0x0000FFFFu) { n += 16u; x <<= 16; }
    if (x <= 0x00FFFFFFu) { n += 8u; x <<= 8; }
    if (x <= 0x0FFFFFFFu) { n += 4u; x <<= 4; }
    if (x <= 0x3FFFFFFFu) { n += 2u; x <<= 2; }
    if (x <= 0x7FFFFFFFu) { n += 1u; }
    return n;
}
/* floor(n / d) for n >= 0, d >= 1 (the generator proved both), with 32-bit divides only (a 64-bit
 * '/' would call libgcc's __aeabi_ldivmod on a 32-bit core): one divide when both fit; a 32-bit d
 * and a quotient below 2^32 (the M/T division's case) by two-digit long division on 16-bit
 * digits (Hacker's Delight, divlu: two divides and at most two corrections each); else
 * shift-subtract over the quotient's bits */
static inline int64_t ds_div64(int64_t n, int64_t d) {
    uint64_t un = (uint64_t)n, ud = (uint64_t)d, q = 0u, bit = 1u;
    if (un < ud) return 0;
    if ((un >> 32) == 0u) return (int64_t)((uint32_t)un / (uint32_t)ud);
    if ((ud >> 32) == 0u && (un >> 32) < ud) {
        uint32_t v = (uint32_t)ud, u1 = (uint32_t)(un >> 32), u0 = (uint32_t)un;
        uint32_t s = ds_nlz32(v), vn1, vn0, un32, un10, un1, un0, q1, q0, rhat, un21;
        v <<= s;
        vn1 = v >> 16;
        vn0 = v & 0xFFFFu;
        un32 = s ? (u1 << s) | (u0 >> (32u - s)) : u1;
        un10 = u0 << s;
        un1 = un10 >> 16;
        un0 = un10 & 0xFFFFu;
        q1 = un32 / vn1;
        rhat = un32 - q1 * vn1;
        while (q1 >= 0x10000u || q1 * vn0 > ((rhat << 16) | un1)) {
            q1--;
            rhat += vn1;
            if (rhat >= 0x10000u) break;
        }
        un21 = (un32 << 16) + un1 - q1 * v;  /* modulo 2^32: the true remainder is below v */
        q0 = un21 / vn1;
        rhat = un21 - q0 * vn1;
        while (q0 >= 0x10000u || q0 * vn0 > ((rhat << 16) | un0)) {
            q0--;
            rhat += vn1;
            if (rhat >= 0x10000u) break;
        }
        return (int64_t)(((uint64_t)q1 << 16) | q0);
    }
    while (ud < un && (ud >> 62) == 0u) {
        ud <<= 1;
        bit <<= 1;
    }
    while (bit != 0u) {
        if (un >= ud) {
            un -= ud;
            q |= bit;
        }
        ud >>= 1;
        bit >>= 1;
    }
    return (int64_t)q;
}
"""
