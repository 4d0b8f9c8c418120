/* test_status.c - version, status names and messages, the thread-local error detail. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>

#include "core/core.h"
#include "kdrt.h"

static void test_version(void **state)
{
    (void)state;
    char expect[32];
    snprintf(expect, sizeof expect, "%d.%d.%d", KDRT_VERSION_MAJOR, KDRT_VERSION_MINOR, KDRT_VERSION_PATCH);
    assert_string_equal(kdrt_version_string(), expect);
    assert_int_equal(kdrt_version_number(), KDRT_VERSION_NUMBER);
}

static void test_status_names(void **state)
{
    (void)state;
    assert_string_equal(kdrt_status_name(KDRT_OK), "KDRT_OK");
    assert_string_equal(kdrt_status_name(KDRT_ERR_PARSE), "KDRT_ERR_PARSE");
    assert_string_equal(kdrt_status_name(KDRT_ERR_CHECKSUM), "KDRT_ERR_CHECKSUM");
    assert_string_equal(kdrt_status_name((kdrt_status)-999), "KDRT_UNKNOWN_STATUS");
    assert_string_equal(kdrt_status_string(KDRT_OK), "success");
    assert_string_equal(kdrt_status_string(KDRT_ERR_OUT_OF_MEMORY), "out of memory");
    assert_string_equal(kdrt_status_string((kdrt_status)12345), "unknown status");
}

/* Published values never change: pin them. */
static void test_status_values(void **state)
{
    (void)state;
    assert_int_equal(KDRT_OK, 0);
    assert_int_equal(KDRT_ERR_INVALID_ARGUMENT, -1);
    assert_int_equal(KDRT_ERR_OUT_OF_MEMORY, -2);
    assert_int_equal(KDRT_ERR_IO, -3);
    assert_int_equal(KDRT_ERR_PARSE, -4);
    assert_int_equal(KDRT_ERR_FORMAT, -5);
    assert_int_equal(KDRT_ERR_VERSION, -6);
    assert_int_equal(KDRT_ERR_CHECKSUM, -7);
    assert_int_equal(KDRT_ERR_CANCELLED, -8);
    assert_int_equal(KDRT_ERR_UNSUPPORTED, -9);
    assert_int_equal(KDRT_ERR_INVALID_STATE, -10);
    assert_int_equal(KDRT_ERR_LIMIT, -11);
    assert_int_equal(KDRT_ERR_INTERNAL, -12);
    /* every code has a distinct name */
    const kdrt_status all[] = {
#define X(name, value, message) KDRT_##name,
        KDRT_STATUS_MAP(X)
#undef X
    };
    size_t n = sizeof all / sizeof all[0];
    for (size_t i = 0; i < n; i++)
        for (size_t j = i + 1; j < n; j++)
            assert_string_not_equal(kdrt_status_name(all[i]), kdrt_status_name(all[j]));
}

static void *other_thread(void *arg)
{
    (void)arg;
    /* a fresh thread sees no message from the main thread */
    if (kdrt_last_error()[0] != '\0') return (void *)1;
    kdrt__fail(KDRT_ERR_IO, "thread message");
    return NULL;
}

static void test_last_error_thread_local(void **state)
{
    (void)state;
    kdrt_status s = kdrt__fail(KDRT_ERR_PARSE, "%s:%d: %s", "a.obj", 12, "bad");
    assert_int_equal(s, KDRT_ERR_PARSE);
    assert_string_equal(kdrt_last_error(), "a.obj:12: bad");
    pthread_t t;
    void *ret = (void *)2;
    assert_int_equal(pthread_create(&t, NULL, other_thread, NULL), 0);
    pthread_join(t, &ret);
    assert_null(ret);
    assert_string_equal(kdrt_last_error(), "a.obj:12: bad");
}

static void test_public_error_message(void **state)
{
    (void)state;
    kdrt_scene *scene = (kdrt_scene *)1;
    assert_int_equal(kdrt_scene_load(NULL, NULL, &scene), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(scene);
    assert_non_null(strstr(kdrt_last_error(), "path is NULL"));
    assert_int_equal(kdrt_scene_load("x.obj", NULL, NULL), KDRT_ERR_INVALID_ARGUMENT);
}

/* ABI: struct sizes are part of the interface. */
static void test_struct_sizes(void **state)
{
    (void)state;
    assert_int_equal(sizeof(kdrt_ray), 32);
    assert_int_equal(sizeof(kdrt_hit), 16);
    assert_int_equal(sizeof(kdrt_material), 80);
    assert_int_equal(sizeof(kdrt_light), 92);
    assert_int_equal(sizeof(kdrt_scene_info), 80);
    assert_int_equal(sizeof(kdrt_tree_stats), 80);
    assert_int_equal(sizeof(kdrt_build_options), 16 + 2 * sizeof(void *) + 8);
    assert_int_equal(sizeof(kdrt_ray_batch), 48);
    assert_int_equal(sizeof(kdrt_status), 4);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_version),
        cmocka_unit_test(test_status_names),
        cmocka_unit_test(test_status_values),
        cmocka_unit_test(test_last_error_thread_local),
        cmocka_unit_test(test_public_error_message),
        cmocka_unit_test(test_struct_sizes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
