/* status.c - status names, messages, the thread-local detail message, version. */
#include "core/core.h"

#include <stdio.h>
#include <string.h>

#define KDRT__STR2(x) #x
#define KDRT__STR(x) KDRT__STR2(x)

const char *kdrt_version_string(void)
{
    return KDRT__STR(KDRT_VERSION_MAJOR) "." KDRT__STR(KDRT_VERSION_MINOR) "." KDRT__STR(KDRT_VERSION_PATCH);
}

uint32_t kdrt_version_number(void) { return KDRT_VERSION_NUMBER; }

const char *kdrt_status_name(kdrt_status status)
{
    switch (status) {
#define KDRT_X_NAME(name, value, message) case KDRT_##name: return "KDRT_" #name;
        KDRT_STATUS_MAP(KDRT_X_NAME)
#undef KDRT_X_NAME
    default: return "KDRT_UNKNOWN_STATUS";
    }
}

const char *kdrt_status_string(kdrt_status status)
{
    switch (status) {
#define KDRT_X_STRING(name, value, message) case KDRT_##name: return message;
        KDRT_STATUS_MAP(KDRT_X_STRING)
#undef KDRT_X_STRING
    default: return "unknown status";
    }
}

/* 1 KiB is enough for "path:line: what" with a long path; longer messages are truncated. */
static __thread char last_error[1024];

const char *kdrt_last_error(void) { return last_error; }

void kdrt__clear_error(void) { last_error[0] = '\0'; }

kdrt_status kdrt__failv(kdrt_status status, const char *fmt, va_list ap)
{
    vsnprintf(last_error, sizeof last_error, fmt, ap);
    return status;
}

kdrt_status kdrt__fail(kdrt_status status, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    kdrt__failv(status, fmt, ap);
    va_end(ap);
    return status;
}
