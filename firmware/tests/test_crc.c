#include "harness.h"
#include "locar/crc.h"

static void check_values(void **state)
{
    const char *s = "123456789";
    assert_int_equal(crc16_ccitt(s, 9), 0x29B1);
    assert_int_equal(crc16_kermit(s, 9), 0x2189);
    assert_int_equal(crc32_ieee(s, 9), 0xCBF43926u);
    assert_int_equal(crc32_ieee("", 0), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {cmocka_unit_test(check_values)};
    return cmocka_run_group_tests(tests, NULL, NULL);
}
