// Tests: small DICOM CT slices written element by element (Part 10, explicit VR little
// endian), so that a series and each damage to it (a cut, a copy, a tilt, a gap, a field)
// can be made exactly, without ITK.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace sparse::test {

struct DicomSlice
{
    std::string seriesUid = "1.2.826.0.1.3680043.2.1125.7.1";
    std::string sopInstanceUid;             ///< empty: seriesUid + "." + instanceNumber
    int instanceNumber = 1;
    int rows = 6, columns = 9;
    std::string pixelSpacing = "0.8\\0.5";  ///< row spacing \ column spacing, mm
    std::string position = "10\\-20\\30";   ///< ImagePositionPatient, LPS mm
    std::string orientation = "1\\0\\0\\0\\1\\0";
    std::string sliceThickness = "2";
    std::string seriesNumber = "1";
    std::vector<std::uint16_t> pixels;      ///< rows x columns, row by row; empty: value(i, j)

    /// The pixel at column @a i, row @a j of a slice whose instance number is @a k.
    static std::uint16_t value(int i, int j, int k) { return std::uint16_t(100 + i + 10 * j + 100 * k); }

    std::vector<unsigned char> bytes() const
    {
        std::vector<unsigned char> out(128, 0);
        out.insert(out.end(), {'D', 'I', 'C', 'M'});
        const std::string sop = sopInstanceUid.empty() ? seriesUid + "." + std::to_string(instanceNumber) : sopInstanceUid;
        std::vector<unsigned char> meta;
        element(meta, 0x0002, 0x0001, "OB", std::string("\0\1", 2));
        element(meta, 0x0002, 0x0002, "UI", uid("1.2.840.10008.5.1.4.1.1.2"));
        element(meta, 0x0002, 0x0003, "UI", uid(sop));
        element(meta, 0x0002, 0x0010, "UI", uid("1.2.840.10008.1.2.1"));
        element(meta, 0x0002, 0x0012, "UI", uid("1.2.826.0.1.3680043.2.1125.7"));
        const std::uint32_t metaLength = std::uint32_t(meta.size());
        element(out, 0x0002, 0x0000, "UL", std::string(reinterpret_cast<const char*>(&metaLength), 4));
        out.insert(out.end(), meta.begin(), meta.end());
        element(out, 0x0008, 0x0008, "CS", text("ORIGINAL\\PRIMARY\\AXIAL"));
        element(out, 0x0008, 0x0016, "UI", uid("1.2.840.10008.5.1.4.1.1.2"));
        element(out, 0x0008, 0x0018, "UI", uid(sop));
        element(out, 0x0008, 0x0060, "CS", text("CT"));
        // A sequence of undefined length, its item too: a cut inside it is where GDCM aborted.
        tag(out, 0x0008, 0x1140, "SQ");
        length32(out, 0xFFFFFFFFu);
        tag(out, 0xFFFE, 0xE000, nullptr);
        length32(out, 0xFFFFFFFFu);
        element(out, 0x0008, 0x1150, "UI", uid("1.2.840.10008.5.1.4.1.1.2"));
        element(out, 0x0008, 0x1155, "UI", uid(seriesUid + ".900"));
        tag(out, 0xFFFE, 0xE00D, nullptr);
        length32(out, 0);
        tag(out, 0xFFFE, 0xE0DD, nullptr);
        length32(out, 0);
        element(out, 0x0010, 0x0010, "PN", text("Test^Slice"));
        element(out, 0x0010, 0x0020, "LO", text("sparse"));
        element(out, 0x0018, 0x0050, "DS", text(sliceThickness));
        element(out, 0x0020, 0x000D, "UI", uid("1.2.826.0.1.3680043.2.1125.7.0"));
        element(out, 0x0020, 0x000E, "UI", uid(seriesUid));
        element(out, 0x0020, 0x0011, "IS", text(seriesNumber));
        element(out, 0x0020, 0x0013, "IS", text(std::to_string(instanceNumber)));
        element(out, 0x0020, 0x0032, "DS", text(position));
        element(out, 0x0020, 0x0037, "DS", text(orientation));
        element(out, 0x0028, 0x0002, "US", u16(1));
        element(out, 0x0028, 0x0004, "CS", text("MONOCHROME2"));
        element(out, 0x0028, 0x0010, "US", u16(rows));
        element(out, 0x0028, 0x0011, "US", u16(columns));
        element(out, 0x0028, 0x0030, "DS", text(pixelSpacing));
        element(out, 0x0028, 0x0100, "US", u16(16));
        element(out, 0x0028, 0x0101, "US", u16(16));
        element(out, 0x0028, 0x0102, "US", u16(15));
        element(out, 0x0028, 0x0103, "US", u16(0));
        element(out, 0x0028, 0x1052, "DS", text("0"));
        element(out, 0x0028, 0x1053, "DS", text("1"));
        std::vector<std::uint16_t> p = pixels;
        if (p.empty()) {
            for (int j = 0; j < rows; ++j) for (int i = 0; i < columns; ++i) p.push_back(value(i, j, instanceNumber));
        }
        element(out, 0x7FE0, 0x0010, "OW", std::string(reinterpret_cast<const char*>(p.data()), p.size() * 2));
        return out;
    }

    /// Write to @a path, its first @a keep bytes only when given.
    void write(const std::string& path, size_t keep = size_t(-1)) const
    {
        const std::vector<unsigned char> b = bytes();
        std::ofstream(path, std::ios::binary)
            .write(reinterpret_cast<const char*>(b.data()), std::streamsize(keep < b.size() ? keep : b.size()));
    }

private:
    static std::string uid(const std::string& s) { return s.size() % 2 ? s + '\0' : s; }
    static std::string text(const std::string& s) { return s.size() % 2 ? s + ' ' : s; }
    static std::string u16(int v) { const std::uint16_t x = std::uint16_t(v); return std::string(reinterpret_cast<const char*>(&x), 2); }
    static void tag(std::vector<unsigned char>& out, unsigned group, unsigned elem, const char* vr)
    {
        const unsigned char t[4] = {static_cast<unsigned char>(group & 0xFF), static_cast<unsigned char>(group >> 8),
                                    static_cast<unsigned char>(elem & 0xFF), static_cast<unsigned char>(elem >> 8)};
        out.insert(out.end(), t, t + 4);
        if (!vr) return;
        out.insert(out.end(), {static_cast<unsigned char>(vr[0]), static_cast<unsigned char>(vr[1])});
        const std::string v = vr;
        if (v == "OB" || v == "OW" || v == "SQ" || v == "UN" || v == "UT") out.insert(out.end(), {0, 0});
    }
    static void length32(std::vector<unsigned char>& out, std::uint32_t n)
    {
        for (int i = 0; i < 4; ++i) out.push_back(static_cast<unsigned char>(n >> (8 * i)));
    }
    static void element(std::vector<unsigned char>& out, unsigned group, unsigned elem, const char* vr, const std::string& value)
    {
        tag(out, group, elem, vr);
        const std::string v = vr;
        if (v == "OB" || v == "OW" || v == "SQ" || v == "UN" || v == "UT") {
            length32(out, std::uint32_t(value.size()));
        } else {
            out.push_back(static_cast<unsigned char>(value.size() & 0xFF));
            out.push_back(static_cast<unsigned char>(value.size() >> 8));
        }
        out.insert(out.end(), value.begin(), value.end());
    }
};

/// A series of @a n slices (instance numbers 1..n) 2 mm apart along z from z = 30, written
/// to DIR/slice_NNN.dcm.
inline std::vector<DicomSlice> dicomSeries(int n)
{
    std::vector<DicomSlice> out;
    for (int k = 1; k <= n; ++k) {
        DicomSlice s;
        s.instanceNumber = k;
        s.position = "10\\-20\\" + std::to_string(30 + 2 * (k - 1));
        out.push_back(s);
    }
    return out;
}

inline std::string dicomSliceName(int k)
{
    char name[32];
    std::snprintf(name, sizeof name, "slice_%03d.dcm", k);
    return name;
}

inline void writeDicomSeries(const std::string& dir, const std::vector<DicomSlice>& slices)
{
    for (const DicomSlice& s : slices) s.write(dir + "/" + dicomSliceName(s.instanceNumber));
}

} // namespace sparse::test
