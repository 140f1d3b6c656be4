/* Whitespace-separated decimal numbers to doubles: the hot loop of the text-dump reader.
 *
 * Numbers as LIGGGHTS writes them ("%g": sign, digits, optional point, optional
 * exponent) take the exact fast path: a mantissa of at most 19 digits below 2^53 scaled
 * by an exactly representable power of ten (|e| <= 22) is one correctly rounded
 * multiplication or division (Clinger's fast path). Anything else (longer mantissas,
 * larger exponents, nan, inf) falls back to strtod, so every result equals strtod's.
 *
 * parse_doubles returns the number of values written, or -(position + 1) of the first
 * byte that does not start a number.
 */
#include <stdint.h>
#include <stdlib.h>

static const double POW10[23] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int is_space(char c) { return c == ' ' || c == '\n' || c == '\t' || c == '\r'; }

long parse_doubles(const char *buf, long len, double *out, long maxn)
{
    const char *p = buf, *end = buf + len;
    long n = 0;
    while (n < maxn) {
        while (p < end && is_space(*p)) p++;
        if (p >= end) break;
        const char *start = p;
        int neg = 0;
        if (*p == '-' || *p == '+') { neg = (*p == '-'); p++; }
        uint64_t mant = 0;
        int digits = 0, frac = 0, any = 0, dropped = 0;
        while (p < end && *p >= '0' && *p <= '9') {
            if (digits < 19) { mant = mant * 10 + (uint64_t)(*p - '0'); if (mant) digits++; }
            else dropped = 1;        /* more than 19 significant digits: slow path */
            p++; any = 1;
        }
        if (p < end && *p == '.') {
            p++;
            while (p < end && *p >= '0' && *p <= '9') {
                if (digits < 19) { mant = mant * 10 + (uint64_t)(*p - '0'); if (mant) digits++; frac++; }
                else dropped = 1;
                p++; any = 1;
            }
        }
        int ex = 0, exneg = 0, exdig = 0;
        if (any && p < end && (*p == 'e' || *p == 'E')) {
            const char *q = p + 1;
            if (q < end && (*q == '-' || *q == '+')) { exneg = (*q == '-'); q++; }
            while (q < end && *q >= '0' && *q <= '9') { if (ex < 10000) ex = ex * 10 + (*q - '0'); q++; exdig++; }
            if (exdig) p = q;
        }
        int e10 = (exneg ? -ex : ex) - frac;
        int clean = any && !dropped && (p >= end || is_space(*p));
        if (clean && mant < ((uint64_t)1 << 53) && e10 >= -22 && e10 <= 22) {
            double v = (double)mant;
            v = e10 >= 0 ? v * POW10[e10] : v / POW10[-e10];
            out[n++] = neg ? -v : v;
            continue;
        }
        /* slow path: let the C library decide (also nan, inf, odd forms) */
        char *stop;
        double v = strtod(start, &stop);
        if (stop == start || (stop < end && !is_space(*stop))) return -(long)(start - buf) - 1;
        out[n++] = v;
        p = stop;
    }
    return n;
}
