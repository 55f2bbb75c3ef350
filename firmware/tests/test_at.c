#include <string.h>

#include "harness.h"
#include "locar/at.h"

static at_line_status_t feed(at_line_t *l, const char *s)
{
    at_line_status_t last = AT_LINE_PENDING;
    for (; *s; s++) {
        at_line_status_t r = at_line_feed(l, (uint8_t)*s);
        if (r != AT_LINE_PENDING) last = r;
    }
    return last;
}

static void line_assembly(void **state)
{
    at_line_t l;
    at_line_init(&l);
    assert_int_equal(feed(&l, "AT+RATE 50"), AT_LINE_PENDING);
    assert_int_equal(at_line_feed(&l, '\r'), AT_LINE_READY);
    assert_string_equal(l.buf, "AT+RATE 50");
    /* the \n of a \r\n pair is not an empty second line */
    assert_int_equal(at_line_feed(&l, '\n'), AT_LINE_PENDING);
    assert_int_equal(feed(&l, "AT\n"), AT_LINE_READY);
    assert_string_equal(l.buf, "AT");
    /* backspace edits */
    assert_int_equal(feed(&l, "AT+IDX\b 3\n"), AT_LINE_READY);
    assert_string_equal(l.buf, "AT+ID 3");
}

static void overlong_and_garbage_lines_are_discarded_whole(void **state)
{
    at_line_t l;
    at_line_init(&l);
    char big[300];
    memset(big, 'A', sizeof big - 1);
    big[sizeof big - 1] = '\0';
    assert_int_equal(feed(&l, big), AT_LINE_PENDING);
    assert_int_equal(at_line_feed(&l, '\n'), AT_LINE_TOO_LONG);
    assert_string_equal(l.buf, "");
    /* the next line is clean */
    assert_int_equal(feed(&l, "AT+ID\n"), AT_LINE_READY);
    assert_string_equal(l.buf, "AT+ID");
    assert_int_equal(feed(&l, "AT\x01\xff+ID\n"), AT_LINE_BAD_CHAR);
    assert_int_equal(feed(&l, "AT+TIME\r"), AT_LINE_READY);
    assert_string_equal(l.buf, "AT+TIME");
    /* exactly AT_LINE_MAX-1 characters still fit */
    memset(big, 'B', AT_LINE_MAX - 1);
    big[AT_LINE_MAX - 1] = '\0';
    assert_int_equal(feed(&l, big), AT_LINE_PENDING);
    assert_int_equal(at_line_feed(&l, '\n'), AT_LINE_READY);
    assert_int_equal(strlen(l.buf), AT_LINE_MAX - 1);
}

static void tokenising(void **state)
{
    at_command_t c;
    assert_int_equal(at_parse("at+rate 50", &c), AT_PARSE_OK);
    assert_string_equal(c.name, "RATE");
    assert_int_equal(c.argc, 1);
    assert_string_equal(c.args[0], "50");
    assert_int_equal(at_parse("AT+CALIBRATE=1,2  3", &c), AT_PARSE_OK);
    assert_int_equal(c.argc, 3);
    assert_string_equal(c.args[2], "3");
    assert_int_equal(at_parse("AT+ID?", &c), AT_PARSE_OK);
    assert_int_equal(c.argc, 0);
    assert_int_equal(at_parse("AT", &c), AT_PARSE_OK);
    assert_string_equal(c.name, "");
    assert_int_equal(at_parse("   ", &c), AT_PARSE_EMPTY);
    assert_int_equal(at_parse("HELLO", &c), AT_PARSE_NOT_AT);
    assert_int_equal(at_parse("AT+", &c), AT_PARSE_BAD_NAME);
    assert_int_equal(at_parse("AT+R$TE", &c), AT_PARSE_BAD_NAME);
    assert_int_equal(at_parse("ATX", &c), AT_PARSE_BAD_NAME);
    assert_int_equal(at_parse("AT+AVERYVERYLONGCOMMANDNAME", &c), AT_PARSE_BAD_NAME);
    assert_int_equal(at_parse("AT+X 1 2 3 4 5", &c), AT_PARSE_TOO_MANY_ARGS);
}

static void an_equals_sign_without_a_value_is_one_empty_argument(void **state)
{
    at_command_t c;
    static const char *lines[] = {"AT+RATE=", "AT+RATE= ", "AT+RATE=,", "AT+RATE= , "};
    for (size_t i = 0; i < sizeof lines / sizeof lines[0]; i++) {
        assert_int_equal(at_parse(lines[i], &c), AT_PARSE_OK);
        assert_string_equal(c.name, "RATE");
        assert_int_equal(c.argc, 1);
        assert_string_equal(c.args[0], "");
    }
    assert_int_equal(at_parse("AT+RATE= 50", &c), AT_PARSE_OK); /* a value after the '=' is the argument */
    assert_int_equal(c.argc, 1);
    assert_string_equal(c.args[0], "50");
    assert_int_equal(at_parse("AT+RATE ", &c), AT_PARSE_OK); /* a bare command (read-back) stays bare */
    assert_int_equal(c.argc, 0);
}

static void integers(void **state)
{
    long v;
    assert_true(at_parse_int("100", 0, 1000, &v));
    assert_int_equal(v, 100);
    assert_true(at_parse_int("0xDECA", 0, 0xFFFF, &v));
    assert_int_equal(v, 0xDECA);
    assert_true(at_parse_int("-90", -120, 0, &v));
    assert_int_equal(v, -90);
    assert_false(at_parse_int("", 0, 10, &v));
    assert_false(at_parse_int("-", -10, 10, &v));
    assert_false(at_parse_int("12a", 0, 100, &v));
    assert_false(at_parse_int("11", 0, 10, &v));
    assert_false(at_parse_int("99999999999999", 0, 0x7FFFFFFF, &v));
    assert_false(at_parse_int("0x", 0, 10, &v));
}

static void integers_take_a_sign_only_where_it_means_something(void **state)
{
    long v = 12345;
    /* where the range has no negative values a sign means nothing, so none is taken: "-0" is not 0 */
    static const char *unsigned_bad[] = {"-0", "-00", "-0x0", "-0X00", "-5", "+5", "+0", "+0x5", "--5", "-+5",
                                         "+-5", "", "-", "+", "0x", "-0x", "+0x", "0x-5", "0x+5", " 5", "5 ",
                                         "5x", "x5", "5.0", "1e3", "0x1G", "0b101", "5-", "5+",
                                         "99999999999999999999", "-99999999999999999999", "2147483648",
                                         "0xFFFFFFFFFFFFFFFFFFFF", "0x80000000"};
    for (size_t i = 0; i < sizeof unsigned_bad / sizeof unsigned_bad[0]; i++) {
        if (at_parse_int(unsigned_bad[i], 0, 0x7FFFFFFF, &v)) fail_msg("accepted \"%s\" for 0..0x7FFFFFFF", unsigned_bad[i]);
        if (at_parse_int(unsigned_bad[i], 0, 10000, &v)) fail_msg("accepted \"%s\" for 0..10000", unsigned_bad[i]);
    }
    /* where it has (AT+RSSI: -120..0) '-' is meaningful, but not on zero, and '+' never is */
    static const char *signed_bad[] = {"-0", "-00", "-0x0", "+0", "+90", "+5", "--90", "-+90", "-", "+", "-x",
                                       "-90x", "-9 0", "-99999999999999999999", "-2147483648"};
    for (size_t i = 0; i < sizeof signed_bad / sizeof signed_bad[0]; i++)
        if (at_parse_int(signed_bad[i], -0x7FFFFFFF, 0x7FFFFFFF, &v)) fail_msg("accepted \"%s\" for a signed range", signed_bad[i]);
    assert_int_equal(v, 12345); /* a rejected text writes nothing */
    /* what was accepted before still is */
    static const struct {
        const char *text;
        long min, max, value;
    } good[] = {{"0", 0, 10000, 0},           {"00", 0, 10000, 0},          {"010", 0, 10000, 10},
                {"10000", 0, 10000, 10000},   {"0x0", 0, 0xFFFE, 0},        {"0XdeCA", 0, 0xFFFE, 0xDECA},
                {"2147483647", 0, 0x7FFFFFFF, 0x7FFFFFFF}, {"0", -120, 0, 0}, {"-1", -120, 0, -1},
                {"-120", -120, 0, -120},      {"-0x78", -120, 0, -120},     {"-2147483647", -0x7FFFFFFF, 0, -0x7FFFFFFF}};
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        if (!at_parse_int(good[i].text, good[i].min, good[i].max, &v)) fail_msg("rejected \"%s\"", good[i].text);
        assert_int_equal(v, good[i].value);
    }
}

static void textbuf_never_overflows(void **state)
{
    char buf[8];
    textbuf_t tb;
    textbuf_init(&tb, buf, sizeof buf);
    textbuf_printf(&tb, "%s", "abc");
    assert_false(tb.truncated);
    textbuf_printf(&tb, "%s", "defghijk");
    assert_true(tb.truncated);
    assert_int_equal(strlen(buf), 7);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(line_assembly),
        cmocka_unit_test(overlong_and_garbage_lines_are_discarded_whole),
        cmocka_unit_test(tokenising),
        cmocka_unit_test(an_equals_sign_without_a_value_is_one_empty_argument),
        cmocka_unit_test(integers),
        cmocka_unit_test(integers_take_a_sign_only_where_it_means_something),
        cmocka_unit_test(textbuf_never_overflows),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
