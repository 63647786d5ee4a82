/* kbref's CSV rows in C: the fast path of kbref.io's strict CSV reader and writer.
 * NOT IN PAPER (input and output). Plain C99 (and GCC's unsigned __int128), libc only; reentrant
 * after kbcsv_init(). The grammar and the messages belong to kbref.io: these functions take the
 * rows that are plainly right and hand every other line back to it. */
#ifndef KBCSV_H
#define KBCSV_H

/* Why kbcsv_parse stopped. */
enum { KBCSV_END = 0,        /* the whole of a final buffer is read */
       KBCSV_NEED_MORE = 1,  /* the rest of the buffer is a partial line: call again with more */
       KBCSV_FULL = 2,       /* max_rows rows read */
       KBCSV_SLOW_LINE = 3   /* the line at buf + *used is not plainly a row of finite numbers:
                                kbref.io reads it (a refusal, an `unsupported` or nan word, …) */
};

/* Once, before any other call (the C locale for strtod_l). 0, or −1 without it. */
int kbcsv_init(void);

/* Reads rows of ncols numbers from buf[0, len), whose first line is line number `line`; blank lines
 * (spaces and tabs) are skipped. `final`: buf ends the input (its last line may lack \n). Writes
 * up to max_rows rows to vals (row-major) with their line numbers in lines; *used is how many bytes
 * were consumed (whole lines), *next_line the number of the line at buf + *used, *stop why it
 * stopped (KBCSV_*). Returns the number of rows. Every value is the correctly rounded double of its
 * decimal text and finite (an overflowing value is a KBCSV_SLOW_LINE). */
long kbcsv_parse(const char *buf, long len, int final, long ncols, long line, long max_rows,
                 double *vals, long *lines, long *used, long *next_line, int *stop);

/* Writes rows × ncols values (row-major) as CSV lines, each value as C's %.17g (Python's
 * f"{x:.17g}", the same characters), into out, which holds at least rows·(ncols·26 + 1) bytes.
 * Returns the number of bytes written. */
long kbcsv_format(const double *vals, long rows, long ncols, char *out);

#endif
