/* What the simulation side needs of the C library on a bare-metal port and newlib would
 * bring with a heap: the plants format their (rare) error messages with vsnprintf, whose
 * number formatting allocates. Linked with --wrap=vsnprintf, the message is the format
 * text itself, unformatted: no heap. */
#include <stdarg.h>
#include <stddef.h>

int __wrap_vsnprintf(char *out, size_t size, const char *format, va_list args);

int __wrap_vsnprintf(char *out, size_t size, const char *format, va_list args)
{
    (void)args;
    size_t n = 0;
    while (format[n]) n++;
    if (size) {
        size_t copy = n < size - 1 ? n : size - 1;
        for (size_t i = 0; i < copy; i++) out[i] = format[i];
        out[copy] = 0;
    }
    return (int)n;
}
