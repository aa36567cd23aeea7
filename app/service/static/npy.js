// A .npy reader (NumPy format versions 1-3): little-endian float32 or float64, C order.
// Float32 data is viewed in place when aligned (numpy pads the header to 64 bytes).

const MAGIC = [0x93, 0x4e, 0x55, 0x4d, 0x50, 0x59]; // \x93NUMPY

/** Parse an ArrayBuffer holding a .npy file; returns {shape, data: Float32Array}. */
export function parseNpy(buffer) {
  const bytes = new Uint8Array(buffer);
  if (bytes.length < 10 || MAGIC.some((b, i) => bytes[i] !== b)) throw new Error("not a .npy file");
  const major = bytes[6];
  const view = new DataView(buffer);
  const start = major === 1 ? 10 : 12;
  const headerLength = major === 1 ? view.getUint16(8, true) : view.getUint32(8, true);
  const header = new TextDecoder(major >= 3 ? "utf-8" : "latin1").decode(bytes.subarray(start, start + headerLength));
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (descr === undefined || shapeText === undefined) throw new Error("malformed .npy header");
  if (/'fortran_order':\s*True/.test(header)) throw new Error(".npy in Fortran order is not supported");
  const shape = shapeText.split(",").map((s) => s.trim()).filter(Boolean).map(Number);
  const count = shape.reduce((a, b) => a * b, 1);
  const offset = start + headerLength;
  const width = descr === "<f4" ? 4 : descr === "<f8" ? 8 : 0;
  if (!width) throw new Error(`unsupported .npy dtype ${descr} (float32 or float64 expected)`);
  if (buffer.byteLength < offset + width * count) throw new Error(".npy file is truncated");
  let data;
  if (width === 8) data = Float32Array.from(new Float64Array(buffer.slice(offset, offset + 8 * count)));
  else if (offset % 4 === 0) data = new Float32Array(buffer, offset, count);
  else data = new Float32Array(buffer.slice(offset, offset + 4 * count));
  return { shape, data };
}
