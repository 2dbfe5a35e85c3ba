/* A single-producer single-consumer byte ring: the UART receive interrupt pushes, the main
 * loop pops. Lock-free on a single core: each side writes only its own index, and a byte
 * is stored before the head that publishes it moves. */
#ifndef GIMBAL_RING_H
#define GIMBAL_RING_H

#include <stdbool.h>
#include <stdint.h>

#define RING_SIZE 512u   /* power of two: at 1 Mbaud, 5 ms of bytes */

typedef struct {
    uint8_t data[RING_SIZE];
    volatile uint32_t head;     /* written by the producer only */
    volatile uint32_t tail;     /* written by the consumer only */
    volatile uint32_t overflows; /* bytes lost because the ring was full (producer) */
} Ring;

static inline void ring_init(Ring *r)
{
    r->head = r->tail = r->overflows = 0;
}

/* ISR: store a byte, or count it lost when full. */
static inline void ring_push(Ring *r, uint8_t byte)
{
    uint32_t head = r->head;
    if (head - r->tail >= RING_SIZE) {
        r->overflows++;
        return;
    }
    r->data[head & (RING_SIZE - 1)] = byte;
    __atomic_signal_fence(__ATOMIC_RELEASE);  /* the byte before the index */
    r->head = head + 1;
}

static inline bool ring_empty(const Ring *r)
{
    return r->head == r->tail;
}

/* Main: take a byte; false when empty. */
static inline bool ring_pop(Ring *r, uint8_t *byte)
{
    uint32_t tail = r->tail;
    if (r->head == tail) return false;
    __atomic_signal_fence(__ATOMIC_ACQUIRE);
    *byte = r->data[tail & (RING_SIZE - 1)];
    r->tail = tail + 1;
    return true;
}

#endif
