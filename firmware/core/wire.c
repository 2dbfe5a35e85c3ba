/* The wire layer (wire.h), as docs/protocol.md specifies it and hardware/protocol.py
 * implements it: the same candidates give the same frames and the same error reasons
 * (tests/firmware/test_firmware_wire.py). */
#include "wire.h"

#include "le.h"

uint16_t wire_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(data[i] << 8);
        for (int bit = 0; bit < 8; bit++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t wire_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            continue;
        }
        out[o++] = in[i];
        if (++code == 0xFF) {   /* a full block of 254 non-zero bytes */
            out[code_at] = code;
            code_at = o++;
            code = 1;
        }
    }
    out[code_at] = code;
    return o;
}

int wire_cobs_decode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0) return -1;
        size_t end = i + code;
        if (end > n) return -1;
        for (size_t k = i + 1; k < end; k++) {
            if (in[k] == 0) return -1;
            out[o++] = in[k];
        }
        i = end;
        if (code != 0xFF && i < n) out[o++] = 0;
    }
    return (int)o;
}

size_t wire_encode(uint8_t *out, uint8_t type, uint16_t seq, uint16_t ack,
                   const uint8_t *payload, size_t length)
{
    uint8_t body[PROTO_MAX_BODY];
    size_t n = PROTO_HEADER_SIZE + length;
    if (n + PROTO_CRC_SIZE > PROTO_MAX_BODY) return 0;
    body[0] = type;
    body[1] = 0;
    le_put16(body + 2, seq);
    le_put16(body + 4, ack);
    for (size_t i = 0; i < length; i++) body[PROTO_HEADER_SIZE + i] = payload[i];
    le_put16(body + n, wire_crc16(body, n));
    n += PROTO_CRC_SIZE;
    out[0] = 0;
    size_t encoded = wire_cobs_encode(body, n, out + 1);
    out[1 + encoded] = 0;
    return encoded + 2;
}

void wire_decoder_init(WireDecoder *d)
{
    d->count = 0;
    d->synced = 0;
}

static int decode_candidate(WireDecoder *d, WireFrame *frame)
{
    if (d->count > WIRE_MAX_ENCODED) return WIRE_ERR_LONG;
    int n = wire_cobs_decode(d->encoded, d->count, d->body);
    if (n < 0) return WIRE_ERR_COBS;
    if (n < PROTO_HEADER_SIZE + PROTO_CRC_SIZE) return WIRE_ERR_SHORT;
    size_t data = (size_t)n - PROTO_CRC_SIZE;
    if (wire_crc16(d->body, data) != le_get16(d->body + data)) return WIRE_ERR_CRC;
    frame->type = d->body[0];
    frame->flags = d->body[1];
    frame->seq = le_get16(d->body + 2);
    frame->ack = le_get16(d->body + 4);
    frame->payload = d->body + PROTO_HEADER_SIZE;
    frame->length = (uint16_t)(data - PROTO_HEADER_SIZE);
    return WIRE_FRAME;
}

int wire_feed(WireDecoder *d, uint8_t byte, WireFrame *frame)
{
    if (byte != 0) {
        if (d->synced) {   /* before the first delimiter bytes are discarded */
            if (d->count < WIRE_MAX_ENCODED) d->encoded[d->count] = byte;
            if (d->count <= WIRE_MAX_ENCODED) d->count++;   /* saturates one past */
        }
        return WIRE_NOTHING;
    }
    int was_synced = d->synced;
    uint16_t count = d->count;
    d->synced = 1;
    if (!was_synced || count == 0) {
        d->count = 0;
        return WIRE_NOTHING;
    }
    int result = decode_candidate(d, frame);
    d->count = 0;
    return result;
}
