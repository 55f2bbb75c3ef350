/* cmocka includes, in the order cmocka needs them. */
#ifndef LOCAR_TEST_HARNESS_H
#define LOCAR_TEST_HARNESS_H
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#endif
