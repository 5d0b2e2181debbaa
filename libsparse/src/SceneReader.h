/// @file SceneReader.h
/// @brief Internal to Scene.cc and SceneFusion.cc: strict reading of the scene's JSON
/// objects, and the readers of its blocks that both files use.
#pragma once

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

namespace sparse::scene_json {

using nlohmann::json;

/// Strict reading of one JSON object: every key must be known, every value of its type.
class Reader
{
public:
    Reader(const json& obj, std::string path, const std::string& source, const std::vector<const char*>& allowed)
        : mObj(obj), mPath(std::move(path)), mSource(source)
    {
        if (!mObj.is_object()) fail(mPath.empty() ? "the scene" : mPath, "expected an object", mObj);
        for (auto it = mObj.begin(); it != mObj.end(); ++it) {
            bool known = false;
            for (const char* a : allowed) known = known || it.key() == a;
            if (!known) {
                std::string list;
                for (const char* a : allowed) list += std::string(list.empty() ? "" : ", ") + a;
                throw FormatError(mSource + ": " + where(it.key()) + ": unknown field (expected one of "
                                  + list + ")");
            }
        }
    }

    bool has(const char* key) const { return mObj.contains(key); }
    const json& at(const char* key) const { return mObj.at(key); }
    std::string where(const std::string& key) const { return mPath.empty() ? key : mPath + "." + key; }
    const std::string& source() const { return mSource; }

    double number(const char* key, double def, double lo = -HUGE_VAL, double hi = HUGE_VAL) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_number()) fail(where(key), "expected a number", v);
        return checkRange(key, v.get<double>(), lo, hi);
    }
    int integer(const char* key, int def, int lo, int hi) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_number_integer()) fail(where(key), "expected an integer", v);
        return int(checkRange(key, double(v.get<long long>()), lo, hi));
    }
    std::string string(const char* key, const std::string& def) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_string()) fail(where(key), "expected a string", v);
        return v.get<std::string>();
    }
    bool boolean(const char* key, bool def) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_boolean()) fail(where(key), "expected true or false", v);
        return v.get<bool>();
    }
    std::vector<double> numbers(const char* key, size_t minN, size_t maxN, double lo = -HUGE_VAL,
                                double hi = HUGE_VAL) const
    {
        const json& v = at(key);
        if (!v.is_array() || v.size() < minN || v.size() > maxN) {
            fail(where(key), minN == maxN ? "expected an array of " + std::to_string(minN) + " numbers"
                                          : "expected an array of " + std::to_string(minN) + " to "
                                                + std::to_string(maxN) + " numbers", v);
        }
        std::vector<double> out;
        for (size_t i = 0; i < v.size(); ++i) {
            if (!v[i].is_number()) fail(where(key) + "[" + std::to_string(i) + "]", "expected a number", v[i]);
            out.push_back(checkRange(key, v[i].get<double>(), lo, hi));
        }
        return out;
    }
    openvdb::Vec3d vec3(const char* key, const openvdb::Vec3d& def) const
    {
        if (!has(key)) return def;
        const auto n = numbers(key, 3, 3);
        return openvdb::Vec3d(n[0], n[1], n[2]);
    }
    openvdb::Vec3s colour(const char* key, const openvdb::Vec3s& def) const
    {
        if (!has(key)) return def;
        const auto n = numbers(key, 3, 3, 0.0, 1.0);
        return openvdb::Vec3s(float(n[0]), float(n[1]), float(n[2]));
    }
    template<typename... Names>
    std::string choice(const char* key, const std::string& def, Names... names) const
    {
        const std::string s = string(key, def);
        for (const char* n : {names...}) if (s == n) return s;
        std::string list;
        for (const char* n : {names...}) list += std::string(list.empty() ? "" : ", ") + n;
        throw ValueError(mSource + ": " + where(key) + ": expected one of " + list + ", got '" + s + "'");
    }

    [[noreturn]] void fail(const std::string& where, const std::string& expected, const json& got) const
    {
        std::string type = got.type_name();
        if (got.is_number()) type = "a number";
        else if (got.is_string()) type = "a string";
        else if (got.is_array()) type = "an array of " + std::to_string(got.size());
        else if (got.is_object()) type = "an object";
        else if (got.is_boolean()) type = "a boolean";
        throw FormatError(mSource + ": " + where + ": " + expected + ", got " + type);
    }

private:
    double checkRange(const char* key, double v, double lo, double hi) const
    {
        if (!std::isfinite(v) || v < lo || v > hi) {
            std::ostringstream os;
            os << mSource << ": " << where(key) << ": expected a value in [" << lo << ", " << hi << "], got " << v;
            throw ValueError(os.str());
        }
        return v;
    }
    const json& mObj;
    std::string mPath;
    const std::string& mSource;
};


/// A control point's material fields (colour, alpha and the Phong terms) from @a r.
void readMaterialFields(const Reader& r, ControlPoint& p);
/// A surface material block at @a path into @a p (defaultSurfaceMaterial()'s fields).
void readSurfaceMaterial(const json& j, const std::string& path, const std::string& source, ControlPoint& p);
/// A transfer-function block at @a path into @a c.
void readClassification(const json& j, const std::string& path, const std::string& source, ClassificationSpec& c);
/// The weight vector at @a key of @a r.
std::vector<float> readWeights(const Reader& r, const char* key);
/// A cutaway block at @a path.
pipeline::Clipping readClip(const json& j, const std::string& path, const std::string& source);
/// The scene's fusion block (SceneFusion.cc), its weights and joint function validated.
void readFusion(const json& j, const std::string& source, FusionSpec& f);

} // namespace sparse::scene_json
