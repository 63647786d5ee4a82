/* kbref's CSV rows in C: the fast path of kbref.io's reader and writer (csvio.h states the contract).
 *
 * NOT IN PAPER (input and output). The grammar is kbref.io's: a row is `ncols` cells separated by
 * commas, each cell [ \t]* NUMBER [ \t]* with NUMBER = [+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?
 * (plain ASCII), a line ends at \n and a \r just before it is dropped; a line of spaces and tabs only
 * is skipped. This file takes only the rows that are plainly right; every other line is handed back
 * to kbref.io, which reads it (or refuses it) in its own words, so the messages are kbref.io's.
 */
#define _GNU_SOURCE
#include "csvio.h"

#include <locale.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static locale_t c_locale = (locale_t)0;

int kbcsv_init(void)
{
    if (c_locale == (locale_t)0)
        c_locale = newlocale(LC_ALL_MASK, "C", (locale_t)0);
    return c_locale == (locale_t)0 ? -1 : 0;
}

/* 10^k exactly for k = 0 … 22 (every one is a double). */
static const double POW10[23] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static const uint64_t POW10_U64[20] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL, 100000000ULL,
    1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL, 10000000000000ULL,
    100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL, 100000000000000000ULL,
    1000000000000000000ULL, 10000000000000000000ULL};

static int is_blank(char c) { return c == ' ' || c == '\t'; }
static int is_digit(char c) { return c >= '0' && c <= '9'; }

/* One NUMBER at s (< end): its value in *out and the first character after it, or NULL when s does
 * not start with one. The value is the correctly rounded double: Clinger's exact case (a mantissa of
 * at most 2^53 scaled by 10^k, |k| ≤ 22, one correctly rounded IEEE operation), else strtod_l in the
 * C locale (glibc's is correctly rounded), on a copy ended by NUL. */
static const char *number(const char *s, const char *end, double *out)
{
    const char *p = s;
    int neg = 0;
    if (p < end && (*p == '+' || *p == '-')) neg = (*p++ == '-');
    uint64_t mant = 0;
    int digits = 0, frac = 0, intd = 0, fracd = 0;
    while (p < end && is_digit(*p)) {
        if (mant < (UINT64_C(1) << 60)) { mant = mant * 10 + (uint64_t)(*p - '0'); if (mant) digits++; }
        else { digits = 99; }
        p++; intd++;
    }
    if (p < end && *p == '.') {
        p++;
        while (p < end && is_digit(*p)) {
            if (mant < (UINT64_C(1) << 60)) { mant = mant * 10 + (uint64_t)(*p - '0'); if (mant) digits++; frac++; }
            else { digits = 99; }
            p++; fracd++;
        }
    }
    if (intd == 0 && fracd == 0) return NULL;
    long e10 = 0;
    if (p < end && (*p == 'e' || *p == 'E')) {
        const char *q = p + 1;
        int eneg = 0;
        if (q < end && (*q == '+' || *q == '-')) eneg = (*q++ == '-');
        if (!(q < end && is_digit(*q))) return NULL;       /* "1e" is not a number in the grammar */
        while (q < end && is_digit(*q)) { if (e10 < 100000) e10 = e10 * 10 + (*q - '0'); q++; }
        if (eneg) e10 = -e10;
        p = q;
    }
    long k = e10 - frac;
    if (digits <= 19 && mant <= (UINT64_C(1) << 53) && k >= -22 && k <= 22) {
        double v = (double)mant;
        v = k >= 0 ? v * POW10[k] : v / POW10[-k];
        *out = neg ? -v : v;
        return p;
    }
    char buf[128];
    size_t len = (size_t)(p - s);
    if (len >= sizeof buf) {                               /* a very long cell: strtod on a heap copy */
        char *h = malloc(len + 1);
        if (!h) return NULL;
        memcpy(h, s, len); h[len] = 0;
        *out = strtod_l(h, NULL, c_locale);
        free(h);
        return p;
    }
    memcpy(buf, s, len); buf[len] = 0;
    *out = strtod_l(buf, NULL, c_locale);
    return p;
}

long kbcsv_parse(const char *buf, long len, int final, long ncols, long line, long max_rows,
                 double *vals, long *lines, long *used, long *next_line, int *stop)
{
    const char *p = buf, *end = buf + len;
    long rows = 0;
    *stop = KBCSV_NEED_MORE;
    while (rows < max_rows) {
        const char *nl = memchr(p, '\n', (size_t)(end - p));
        if (!nl && !final) { *stop = KBCSV_NEED_MORE; break; }
        if (!nl && p == end) { *stop = KBCSV_END; break; }
        const char *le = nl ? nl : end;                    /* the line's text is [p, le) less a \r before \n */
        if (nl && le > p && le[-1] == '\r') le--;
        const char *q = p;
        while (q < le && is_blank(*q)) q++;
        if (q == le) {                                     /* blank: skipped */
            p = nl ? nl + 1 : end; line++;
            continue;
        }
        double *row = vals + rows * ncols;
        long c = 0;
        int ok = 1;
        q = p;
        for (c = 0; c < ncols; c++) {
            while (q < le && is_blank(*q)) q++;
            double v;
            const char *a = number(q, le, &v);
            if (!a || !isfinite(v)) { ok = 0; break; }
            row[c] = v;
            q = a;
            while (q < le && is_blank(*q)) q++;
            if (c + 1 < ncols) {
                if (q < le && *q == ',') q++;
                else { ok = 0; break; }
            }
        }
        if (!ok || q != le) { *stop = KBCSV_SLOW_LINE; break; }
        lines[rows++] = line;
        p = nl ? nl + 1 : end; line++;
    }
    if (rows == max_rows) *stop = KBCSV_FULL;
    *used = (long)(p - buf);
    *next_line = line;
    return rows;
}

static const char PAIRS[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* The decimal digits of d (< 10^17) as 17 characters, leading zeros included: two at a time. */
static void digits17(uint64_t d, char *out)
{
    uint32_t hi = (uint32_t)(d / 100000000u), lo = (uint32_t)(d % 100000000u);   /* 9 and 8 digits */
    for (int i = 15; i >= 9; i -= 2) { memcpy(out + i, PAIRS + 2 * (lo % 100), 2); lo /= 100; }
    for (int i = 7; i >= 1; i -= 2) { memcpy(out + i, PAIRS + 2 * (hi % 100), 2); hi /= 100; }
    out[0] = (char)('0' + hi);
}

/* x > 0 finite → its 17 significant digits D (10^16 ≤ D < 10^17), correctly rounded (ties to even,
 * as printf in the default rounding mode), and E with x ≈ D·10^(E−16); 0 when x is outside the exact
 * integer range this handles (1e-6 … 1e16 roughly): the caller then uses snprintf. */
static int exact17(double x, uint64_t *D, int *E)
{
    int e2;
    double f = frexp(x, &e2);                               /* x = f·2^e2, f in [0.5, 1) */
    uint64_t m = (uint64_t)ldexp(f, 53);                    /* x = m·2^(e2−53), m < 2^53 */
    int s = 53 - e2;                                        /* x = m / 2^s */
    if (s < 0 || s > 120) return 0;
    int E10 = (int)floor((e2 - 1) * 0.30102999566398120);  /* floor(log10 x) estimated; the loop corrects it */
    if (E10 >= -1 && E10 < 22 && x >= POW10[E10 + 1]) E10++;      /* usually right now; the loop checks */
    else if (E10 < -1 && E10 >= -22 && x * POW10[-E10 - 1] >= 1.0) E10++;
    for (int tries = 0; tries < 3; tries++) {
        int k = 16 - E10;                                   /* D = round(m·10^k / 2^s) */
        if (k < 0 || k > 22) return 0;
        unsigned __int128 p10 = k <= 19 ? (unsigned __int128)POW10_U64[k]
                                        : (unsigned __int128)POW10_U64[19] * POW10_U64[k - 19];
        unsigned __int128 num = (unsigned __int128)m * p10;  /* < 2^53·10^22 < 2^127 */
        unsigned __int128 q = s ? num >> s : num, r = s ? num - (q << s) : 0;   /* q: truncated */
        if (q >= (unsigned __int128)POW10_U64[17]) { E10++; continue; }
        if (q < (unsigned __int128)POW10_U64[16]) { E10--; continue; }
        if (s) {                                                /* round half to even */
            unsigned __int128 half = (unsigned __int128)1 << (s - 1);
            if (r > half || (r == half && (q & 1))) q++;
        }
        if (q == (unsigned __int128)POW10_U64[17]) { q = POW10_U64[16]; E10++; }   /* 99…9.5 carries */
        *D = (uint64_t)q; *E = E10;
        return 1;
    }
    return 0;
}

/* x as Python's f"{x:.17g}" writes it (the same text as C's %.17g for finite x; "inf", "-inf",
 * "nan" otherwise) → characters written to out (at least 32 bytes). */
static int format17(double x, char *out)
{
    if (isnan(x)) { memcpy(out, "nan", 3); return 3; }
    if (isinf(x)) { if (x < 0) { memcpy(out, "-inf", 4); return 4; } memcpy(out, "inf", 3); return 3; }
    char *o = out;
    if (signbit(x)) { *o++ = '-'; x = -x; }
    if (x == 0) { *o++ = '0'; return (int)(o - out); }
    uint64_t D;
    int E;
    if (!exact17(x, &D, &E)) {
        char tmp[40];
        int n = snprintf(tmp, sizeof tmp, "%.17g", x);
        memcpy(o, tmp, (size_t)n);
        return (int)(o - out) + n;
    }
    char dg[17];
    digits17(D, dg);
    int last = 16;                                          /* %g drops trailing zeros */
    while (last > 0 && dg[last] == '0') last--;
    if (E >= -4 && E < 17) {                                /* fixed notation */
        if (E >= 0) {
            for (int i = 0; i <= E; i++) *o++ = dg[i];
            if (last > E) { *o++ = '.'; for (int i = E + 1; i <= last; i++) *o++ = dg[i]; }
        } else {
            *o++ = '0'; *o++ = '.';
            for (int i = 0; i < -E - 1; i++) *o++ = '0';
            for (int i = 0; i <= last; i++) *o++ = dg[i];
        }
    } else {                                                /* d.ddde±XX */
        *o++ = dg[0];
        if (last > 0) { *o++ = '.'; for (int i = 1; i <= last; i++) *o++ = dg[i]; }
        *o++ = 'e';
        *o++ = E < 0 ? '-' : '+';
        int a = E < 0 ? -E : E;
        if (a >= 100) *o++ = (char)('0' + a / 100);
        *o++ = (char)('0' + (a / 10) % 10);
        *o++ = (char)('0' + a % 10);
    }
    return (int)(o - out);
}

long kbcsv_format(const double *vals, long rows, long ncols, char *out)
{
    char *o = out;
    for (long i = 0; i < rows; i++) {
        for (long c = 0; c < ncols; c++) {
            if (c) *o++ = ',';
            o += format17(vals[i * ncols + c], o);
        }
        *o++ = '\n';
    }
    return (long)(o - out);
}
