/* AT command line assembly and tokenising. Pure: no I/O, no allocation.
 *
 * Bytes arrive one at a time from the UART. A line ends at '\r' or '\n' (a "\r\n" pair is one end).
 * Lines longer than AT_LINE_MAX-1 characters or holding bytes outside printable ASCII are discarded
 * whole and reported once at their end, so garbage can never leave a half-line behind that would
 * glue onto the next command. */
#ifndef LOCAR_AT_H
#define LOCAR_AT_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AT_LINE_MAX 128 /* including the terminating NUL */
#define AT_MAX_ARGS 4
#define AT_NAME_MAX 16

typedef enum {
    AT_LINE_PENDING = 0, /* no complete line yet */
    AT_LINE_READY,       /* line->buf holds a NUL-terminated line */
    AT_LINE_TOO_LONG,    /* a line ended that was longer than AT_LINE_MAX-1: discarded */
    AT_LINE_BAD_CHAR,    /* a line ended that held a non-printable byte: discarded */
} at_line_status_t;

typedef struct {
    char buf[AT_LINE_MAX];
    uint16_t len;
    bool overflow;
    bool bad_char;
    bool last_was_cr;
} at_line_t;

void at_line_init(at_line_t *line);
at_line_status_t at_line_feed(at_line_t *line, uint8_t byte);

typedef enum {
    AT_PARSE_OK = 0,
    AT_PARSE_EMPTY,        /* blank line: ignored silently */
    AT_PARSE_NOT_AT,       /* does not start with AT */
    AT_PARSE_BAD_NAME,     /* AT+ followed by nothing, or a name too long / with bad characters */
    AT_PARSE_TOO_MANY_ARGS,
} at_parse_status_t;

typedef struct {
    char name[AT_NAME_MAX]; /* upper-cased command name without "AT+", "" for a bare "AT" */
    uint8_t argc;
    char args[AT_MAX_ARGS][AT_LINE_MAX / 2];
} at_command_t;

/* Splits "AT+NAME arg1 arg2" (arguments separated by spaces and/or commas). Case-insensitive name.
 * "AT+NAME=" with nothing after the '=' gives one empty argument (argc 1, args[0] ""). */
at_parse_status_t at_parse(const char *line, at_command_t *out);

/* Strict integer parsing: decimal or 0x-hex digits, the whole string consumed, at most 0x7FFFFFFF in
 * magnitude. A leading '-' is taken only when min < 0, and never on zero ("-0", "-0x0"); '+', spaces,
 * an empty string or any other character are rejected. Returns false (and leaves *out alone) when not
 * such a number or outside [min, max]. */
bool at_parse_int(const char *text, long min, long max, long *out);

/* Bounded text builder used for replies (no allocation, never overflows, remembers truncation). */
typedef struct {
    char *buf;
    size_t cap;
    size_t len;
    bool truncated;
} textbuf_t;

void textbuf_init(textbuf_t *tb, char *buf, size_t cap);
void textbuf_printf(textbuf_t *tb, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#endif
