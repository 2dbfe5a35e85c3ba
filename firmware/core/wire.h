/* The wire layer of docs/protocol.md: CRC-16/CCITT-FALSE, COBS, and frames
 * 0x00 | COBS(header | payload | crc) | 0x00 with resynchronisation on the next 0x00.
 * No allocation: the decoder is a plain struct the caller owns. */
#ifndef GIMBAL_WIRE_H
#define GIMBAL_WIRE_H

#include <stddef.h>
#include <stdint.h>

#include "gimbal_protocol.h"

/* largest candidate between two delimiters (COBS of the largest body) */
#define WIRE_MAX_ENCODED (PROTO_MAX_BODY + 2)
/* largest frame on the wire: delimiters, COBS code bytes, body */
#define WIRE_MAX_FRAME (PROTO_MAX_BODY + 3)

/* What feeding one byte gave (the reasons of hardware/protocol.py's DecodeError). */
enum {
    WIRE_NOTHING = 0,   /* no candidate ended with this byte */
    WIRE_FRAME = 1,     /* a valid frame: see the WireFrame */
    WIRE_ERR_COBS = 2,  /* the COBS code bytes run past the candidate's end */
    WIRE_ERR_SHORT = 3, /* decoded body shorter than header and CRC */
    WIRE_ERR_CRC = 4,   /* CRC mismatch */
    WIRE_ERR_LONG = 5   /* candidate longer than a frame can be */
};

typedef struct {
    uint8_t type, flags;
    uint16_t seq, ack;
    const uint8_t *payload; /* points into the decoder; valid until the next feed */
    uint16_t length;        /* payload bytes */
} WireFrame;

typedef struct {
    uint8_t encoded[WIRE_MAX_ENCODED]; /* the candidate so far */
    uint8_t body[WIRE_MAX_ENCODED];    /* its decoded body */
    uint16_t count;                    /* bytes of the candidate (the first
                                          WIRE_MAX_ENCODED are kept) */
    uint8_t synced;                    /* a delimiter has been seen */
} WireDecoder;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR. */
uint16_t wire_crc16(const uint8_t *data, size_t n);

/* COBS-encode n bytes into out (room for n + n / 254 + 1); returns the bytes written. */
size_t wire_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);

/* Decode a COBS candidate (no delimiters) into out (room for n); returns the decoded
 * length, or -1 when a code byte runs past the end or a zero byte is inside. */
int wire_cobs_decode(const uint8_t *in, size_t n, uint8_t *out);

/* A complete frame into out (room for WIRE_MAX_FRAME); returns the bytes, or 0 when the
 * body (header + payload + CRC) would exceed PROTO_MAX_BODY. */
size_t wire_encode(uint8_t *out, uint8_t type, uint16_t seq, uint16_t ack,
                   const uint8_t *payload, size_t length);

void wire_decoder_init(WireDecoder *d);

/* Feed one received byte; WIRE_FRAME fills *frame. */
int wire_feed(WireDecoder *d, uint8_t byte, WireFrame *frame);

#endif
