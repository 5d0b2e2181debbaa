#!/usr/bin/env python3
"""Seeds for fuzz_dicom: folders of small DICOM CT slices in fuzz_dicom's input form (the
first byte: the number of files - 1 in bits 0-1, names ending .dcm in bit 2; then the files,
of equal length), in each transfer syntax sparse's check parses (explicit and implicit VR
little endian, explicit big endian, deflated), with the damages it refuses (a gap, a tilted
slice, a cut), and GDCM's example file when it is installed.

  python3 fuzz/dicom_seeds.py CORPUS_DIR
"""
import os
import struct
import sys
import zlib

SYNTAX = {'explicit': b'1.2.840.10008.1.2.1', 'implicit': b'1.2.840.10008.1.2', 'big': b'1.2.840.10008.1.2.2',
          'deflated': b'1.2.840.10008.1.2.1.99'}
LONG = ('OB', 'OW', 'SQ', 'UN', 'UT')


def element(group, elem, vr, value, syntax):
    if len(value) % 2:
        value += b'\0' if vr == 'UI' else b' '
    big = syntax == 'big' and group != 2
    order = '>' if big else '<'
    if vr == 'US':
        value = struct.pack(order + 'H', struct.unpack('<H', value)[0])
    if vr == 'OW' and big:
        value = b''.join(value[i + 1:i + 2] + value[i:i + 1] for i in range(0, len(value), 2))
    if syntax == 'implicit' and group != 2:
        return struct.pack('<HHI', group, elem, len(value)) + value
    head = struct.pack(order + 'HH', group, elem) + vr.encode()
    return head + (b'\0\0' + struct.pack(order + 'I', len(value)) if vr in LONG else struct.pack(order + 'H', len(value))) + value


def item(tag, length, syntax):
    return struct.pack(('>' if syntax == 'big' else '<') + 'HHI', 0xFFFE, tag, length)


def us(v):
    return struct.pack('<H', v)


def dicom(k, z, syntax='explicit', uid=b'1.2.826.0.1.3680043.2.1125.7.1', tilt=False, rows=6, cols=9):
    s = 'explicit' if syntax == 'deflated' else syntax
    sop = uid + b'.%d' % k
    meta = (element(2, 1, 'OB', b'\0\1', s) + element(2, 2, 'UI', b'1.2.840.10008.5.1.4.1.1.2', s)
            + element(2, 3, 'UI', sop, s) + element(2, 0x10, 'UI', SYNTAX[syntax], s))
    head = b'\0' * 128 + b'DICM' + element(2, 0, 'UL', struct.pack('<I', len(meta)), s) + meta
    order = '>' if s == 'big' else '<'
    d = element(8, 0x16, 'UI', b'1.2.840.10008.5.1.4.1.1.2', s) + element(8, 0x18, 'UI', sop, s) + element(8, 0x60, 'CS', b'CT', s)
    # A sequence of undefined length, its item too.
    d += struct.pack(order + 'HH', 8, 0x1140) + (b'' if s == 'implicit' else b'SQ\0\0') + struct.pack(order + 'I', 0xFFFFFFFF)
    d += item(0xE000, 0xFFFFFFFF, s) + element(8, 0x1150, 'UI', b'1.2.840.10008.5.1.4.1.1.2', s) + item(0xE00D, 0, s) + item(0xE0DD, 0, s)
    d += element(0x20, 0xE, 'UI', uid, s) + element(0x20, 0x13, 'IS', b'%d' % k, s)
    d += element(0x20, 0x32, 'DS', b'10\\-20\\%d' % z, s)
    d += element(0x20, 0x37, 'DS', b'1\\0\\0\\0\\0.9962\\0.0872' if tilt else b'1\\0\\0\\0\\1\\0', s)
    d += element(0x28, 2, 'US', us(1), s) + element(0x28, 4, 'CS', b'MONOCHROME2', s)
    d += element(0x28, 0x10, 'US', us(rows), s) + element(0x28, 0x11, 'US', us(cols), s)
    d += element(0x28, 0x30, 'DS', b'0.8\\0.5', s) + element(0x28, 0x100, 'US', us(16), s)
    d += element(0x28, 0x101, 'US', us(16), s) + element(0x28, 0x103, 'US', us(0), s)
    d += element(0x7FE0, 0x10, 'OW', b''.join(struct.pack('<H', 100 + i + 100 * k) for i in range(rows * cols)), s)
    if syntax == 'deflated':
        c = zlib.compressobj(9, zlib.DEFLATED, -15)
        d = c.compress(d) + c.flush()
    return head + d


def folder(corpus, name, files, dcm=True):
    n = max(len(f) for f in files)
    first = (len(files) - 1) | (4 if dcm else 0)
    with open(os.path.join(corpus, name), 'wb') as out:
        out.write(bytes([first]) + b''.join(f.ljust(n, b'\0') for f in files))


def main():
    corpus = sys.argv[1]
    os.makedirs(corpus, exist_ok=True)
    for syntax in SYNTAX:
        folder(corpus, 'stack_%s.bin' % syntax, [dicom(k, 30 + 2 * k, syntax) for k in (1, 2, 3)])
    folder(corpus, 'one.bin', [dicom(1, 30)], dcm=False)
    folder(corpus, 'gap.bin', [dicom(1, 30), dicom(2, 32), dicom(3, 36), dicom(4, 38)])
    folder(corpus, 'tilt_two_series.bin', [dicom(1, 30), dicom(2, 32, tilt=True), dicom(3, 34, uid=b'1.2.826.0.1.3680043.2.1125.7.2')])
    folder(corpus, 'cut.bin', [dicom(1, 30), dicom(2, 32)[:300]])
    example = '/usr/share/doc/libgdcm3.0/examples/00191113.dcm'  # JPEG lossless, 4 frames (325 KB: past -max_len, cut)
    if os.path.exists(example):
        with open(example, 'rb') as f:
            folder(corpus, 'gdcm_example.bin', [f.read(8000)])


if __name__ == '__main__':
    main()
