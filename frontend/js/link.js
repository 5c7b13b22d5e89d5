// Binary WebSocket frames (navcore/link.py): 4-byte big-endian header length, JSON header,
// zlib-compressed payload. zlib (RFC 1950) is what DecompressionStream calls 'deflate'.

const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

/** Inflate a zlib stream. */
export async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('deflate'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** {header, payload: Uint8Array} of one binary message; throws Error on a malformed one. */
export async function unpack(buffer) {
  const bytes = buffer instanceof Uint8Array ? buffer : new Uint8Array(buffer);
  if (bytes.byteLength < 4) throw new Error(`malformed link message: ${bytes.byteLength} bytes`);
  const n = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength).getUint32(0, false);
  if (4 + n > bytes.byteLength) throw new Error(`malformed link message: header of ${n} bytes in ${bytes.byteLength}`);
  const header = JSON.parse(new TextDecoder().decode(bytes.subarray(4, 4 + n)));
  const payload = await inflate(bytes.subarray(4 + n));
  return { header, payload };
}

/** The payload as a typed array of `dtype` ('int16' | 'uint8' | 'uint16' | 'float32'), little-endian. */
export function typedPayload(payload, dtype, count) {
  const kinds = { int16: [Int16Array, 2, 'getInt16'], uint16: [Uint16Array, 2, 'getUint16'],
                  uint8: [Uint8Array, 1, null], float32: [Float32Array, 4, 'getFloat32'] };
  const kind = kinds[dtype];
  if (!kind) throw new Error(`dtype: unsupported '${dtype}'`);
  const [Type, size, getter] = kind;
  if (count !== undefined && payload.byteLength !== count * size) {
    throw new Error(`payload: expected ${count * size} bytes for ${count} ${dtype} (got ${payload.byteLength})`);
  }
  const n = payload.byteLength / size;
  if (size === 1) return payload;
  if (LITTLE_ENDIAN) {
    // copy when unaligned
    if (payload.byteOffset % size === 0) return new Type(payload.buffer, payload.byteOffset, n);
    return new Type(payload.slice().buffer, 0, n);
  }
  const view = new DataView(payload.buffer, payload.byteOffset, payload.byteLength);
  const out = new Type(n);
  for (let i = 0; i < n; i++) out[i] = view[getter](i * size, true);
  return out;
}
