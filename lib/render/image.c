/* image.c - PNG and Radiance HDR (stb_image_write), binary PPM and PFM writers, written
 * atomically. */
#include "core/core.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#if defined(__GNUC__)
/* stb declares writers we do not use; the warning fires at the end of the file. */
#  pragma GCC diagnostic ignored "-Wunused-function"
#  pragma GCC diagnostic push
#  pragma GCC diagnostic ignored "-Wmissing-prototypes"
#  pragma GCC diagnostic ignored "-Wsign-compare"
#  pragma GCC diagnostic ignored "-Wpedantic"
#  pragma GCC diagnostic ignored "-Wshadow"
#  pragma GCC diagnostic ignored "-Wstrict-prototypes"
#endif
#define STB_IMAGE_WRITE_STATIC
#define STB_IMAGE_WRITE_IMPLEMENTATION
/* Not STBI_WRITE_NO_STDIO: in the Debian 12 stb (git 20220908) it also hides
 * stbi_write_hdr_to_func, which writes through a callback like the PNG writer. */
#include <stb_image_write.h>
#if defined(__GNUC__)
#  pragma GCC diagnostic pop
#endif

/* Linear [0, 1] -> 8-bit sRGB (IEC 61966-2-1 transfer function), rounded to nearest. */
static double srgb_encode(double v)
{
    return v <= 0.0031308 ? 12.92 * v : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

static double srgb_decode(double s)
{
    return s <= 0.04045 ? s / 12.92 : pow((s + 0.055) / 1.055, 2.4);
}

/* bounds[k] is the smallest linear value that encodes to at least k (k = 1..255): the inverse
 * transfer function at the rounding midpoint (k - 0.5)/255, nudged until it agrees with the
 * forward function. Encoding is then a branch-free 8-step binary search instead of a pow() per
 * channel (which was a tenth of a small frame's time). */
static void srgb_bounds(float bounds[256])
{
    bounds[0] = -INFINITY;
    for (int k = 1; k < 256; k++) {
        float b = (float)srgb_decode((k - 0.5) / 255.0);
        while (b > 0.0f && lrint(srgb_encode(nextafterf(b, 0.0f)) * 255.0) >= k) b = nextafterf(b, 0.0f);
        while (lrint(srgb_encode(b) * 255.0) < k) b = nextafterf(b, INFINITY);
        bounds[k] = b;
    }
}

static unsigned char to_srgb8(const float bounds[256], float v)
{
    if (!(v > 0.0f)) return 0;   /* NaN and negatives */
    unsigned k = 0;
    for (unsigned step = 128; step; step >>= 1)
        if (bounds[k + step] <= v) k += step;
    return (unsigned char)k;
}

static void stb_to_file(void *context, void *data, int size)
{
    FILE *f = context;
    if (size > 0 && fwrite(data, 1, (size_t)size, f) != (size_t)size) {
        /* ferror(f) is checked after the write completes. */
    }
}

static kdrt_image_format format_of(const char *path)
{
    const char *dot = strrchr(path, '.');
    if (!dot) return KDRT_IMAGE_AUTO;
    if (!strcasecmp(dot, ".png")) return KDRT_IMAGE_PNG;
    if (!strcasecmp(dot, ".ppm")) return KDRT_IMAGE_PPM;
    if (!strcasecmp(dot, ".pfm")) return KDRT_IMAGE_PFM;
    if (!strcasecmp(dot, ".hdr")) return KDRT_IMAGE_HDR;
    return KDRT_IMAGE_AUTO;
}

static bool little_endian(void)
{
    const uint16_t one = 1;
    unsigned char b;
    memcpy(&b, &one, 1);
    return b == 1;
}

static bool write_body(FILE *f, const float *rgb, uint32_t w, uint32_t h, kdrt_image_format fmt)
{
    size_t n = (size_t)w * h * 3;
    if (fmt == KDRT_IMAGE_PFM) {
        /* Scale -1: little-endian floats; rows from the bottom (the PFM convention). */
        fprintf(f, "PF\n%u %u\n-1.0\n", w, h);
        bool swap = !little_endian();
        for (uint32_t y = h; y-- > 0;) {
            const float *row = rgb + 3 * (size_t)y * w;
            if (!swap) {
                fwrite(row, sizeof(float), 3 * (size_t)w, f);
                continue;
            }
            for (size_t i = 0; i < 3 * (size_t)w; i++) {
                uint32_t b;
                memcpy(&b, &row[i], 4);
                b = __builtin_bswap32(b);
                fwrite(&b, 4, 1, f);
            }
        }
        return !ferror(f);
    }
    if (fmt == KDRT_IMAGE_HDR) {
        /* RGBE has no sign and no NaN; its exponent byte overflows above about 1.7e38 */
        float *c = malloc(n * sizeof *c);
        if (!c) return false;
        for (size_t i = 0; i < n; i++) c[i] = rgb[i] > 0.0f ? (rgb[i] < 1e38f ? rgb[i] : 1e38f) : 0.0f;
        bool ok = stbi_write_hdr_to_func(stb_to_file, f, (int)w, (int)h, 3, c) != 0;
        free(c);
        return ok && !ferror(f);
    }
    unsigned char *px = malloc(n);
    if (!px) return false;
    float bounds[256];
    srgb_bounds(bounds);
    for (size_t i = 0; i < n; i++) px[i] = to_srgb8(bounds, rgb[i]);
    bool ok;
    if (fmt == KDRT_IMAGE_PPM) {
        fprintf(f, "P6\n%u %u\n255\n", w, h);
        ok = fwrite(px, 1, n, f) == n;
    } else {
        ok = stbi_write_png_to_func(stb_to_file, f, (int)w, (int)h, 3, px, (int)(3 * w)) != 0;
    }
    free(px);
    return ok && !ferror(f);
}

kdrt_status kdrt_image_write(const char *path, const float *rgb, uint32_t w, uint32_t h,
                             kdrt_image_format format)
{
    if (!path || !rgb) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_image_write: NULL %s", path ? "rgb" : "path");
    if (w == 0 || h == 0 || w > 65536 || h > 65536)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_image_write: size %ux%u not in [1, 65536]", w, h);
    kdrt_image_format fmt = format == KDRT_IMAGE_AUTO ? format_of(path) : format;
    if (fmt != KDRT_IMAGE_PNG && fmt != KDRT_IMAGE_PPM && fmt != KDRT_IMAGE_PFM && fmt != KDRT_IMAGE_HDR)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT,
                          "kdrt_image_write: %s: unknown image format (use .png, .ppm, .pfm or .hdr)", path);

    /* Temporary file next to the target so rename() is atomic on the same file system. */
    size_t len = strlen(path);
    char *tmp = malloc(len + 16);
    if (!tmp) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    snprintf(tmp, len + 16, "%s.tmpXXXXXX", path);
    int fd = mkstemp(tmp);
    if (fd < 0) {
        kdrt_status s = kdrt__fail(KDRT_ERR_IO, "%s: cannot create: %s", path, strerror(errno));
        free(tmp);
        return s;
    }
    FILE *f = fdopen(fd, "wb");
    if (!f) {
        close(fd);
        unlink(tmp);
        free(tmp);
        return kdrt__fail(KDRT_ERR_IO, "%s: cannot open: %s", path, strerror(errno));
    }
    bool ok = write_body(f, rgb, w, h, fmt);
    int err = errno;
    if (fclose(f) != 0 && ok) {
        ok = false;
        err = errno;
    }
    /* mkstemp creates the file mode 0600; images are ordinary files. */
    if (ok) {
        mode_t mask = umask(0);
        umask(mask);
        if (chmod(tmp, 0666 & ~mask) != 0) { /* keep 0600: not worth failing the write */ }
    }
    if (ok && rename(tmp, path) != 0) {
        ok = false;
        err = errno;
    }
    if (!ok) {
        unlink(tmp);
        free(tmp);
        return kdrt__fail(KDRT_ERR_IO, "%s: write failed: %s", path, err ? strerror(err) : "error");
    }
    free(tmp);
    kdrt__clear_error();
    return KDRT_OK;
}
