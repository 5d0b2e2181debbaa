#include <sparse/ModelCache.h>

namespace sparse {

namespace {

void addTable(Fingerprint& f, const TransferFunction1D& tf)
{
    for (int i = 0; i < TransferFunction1D::kTableSize; ++i) f.add(tf.tableEntry(i));
    // The table's placement on the value axis.
    f.add(tf.tableIndex(0.0f)).add(tf.tableIndex(1.0f)).add(tf.firstOpaqueValue());
}

} // namespace

std::uint64_t fingerprint(const Classifier& c)
{
    Fingerprint f;
    f.add(c.kind).add(c.channel);
    switch (c.kind) {
    case Classifier::Kind::Function1D:
        addTable(f, c.tf1);
        break;
    case Classifier::Kind::Function2D:
        f.add(c.tf2.levels());
        for (const TransferFunction1D& tf : c.tf2.functions()) addTable(f, tf);
        break;
    case Classifier::Kind::Labels:
        f.add(c.labels.denseMaterials()).add(c.labels.defaultMaterial());
        for (const auto& [id, m] : c.labels.sparseMaterials()) f.add(id).add(m);
        break;
    }
    return f.value();
}

std::uint64_t fingerprint(const WeightFunction& w)
{
    Fingerprint f;
    f.add(w.kind).add(w.constant).add(w.otherwise).add(w.tableInput).add(w.tableValues);
    for (const auto& v : w.tableWeights) f.add(v);
    for (const WeightRule& r : w.rules) {
        f.add(r.weights);
        for (const WeightCondition& c : r.conditions) {
            f.add(c.input).add(c.above).add(c.below).add(c.gradientAbove).add(c.gradientBelow).add(c.ids);
        }
    }
    return f.value();
}

std::uint64_t fingerprint(const Lighting& l)
{
    Fingerprint f;
    f.add(l.ambient);
    for (const Light& light : l.lights) {
        f.add(light.type).add(light.direction).add(light.position).add(light.colour).add(light.intensity);
    }
    return f.value();
}

std::uint64_t fingerprint(const Camera& c)
{
    Fingerprint f;
    f.add(c.projection()).add(c.eye()).add(c.forward()).add(c.up());
    return f.value();
}

std::vector<std::string> ModelCache::keys() const
{
    std::vector<std::string> out;
    for (const Entry& e : mLru) out.push_back(e.key);
    return out;
}

std::vector<ModelCache::Event> ModelCache::takeEvents()
{
    std::vector<Event> out;
    out.swap(mEvents);
    return out;
}

void ModelCache::clear()
{
    mLru.clear();
    mIndex.clear();
    mBytes = 0;
}

void ModelCache::erase(const std::string& key)
{
    const auto it = mIndex.find(key);
    if (it == mIndex.end()) return;
    mBytes -= it->second->bytes;
    mLru.erase(it->second);
    mIndex.erase(it);
}

void ModelCache::insert(const std::string& key, std::shared_ptr<const void> model, size_t bytes)
{
    if (bytes > mBudget) return;  // could never fit: used once, not kept
    while (mBytes + bytes > mBudget) {
        const Entry& last = mLru.back();
        mBytes -= last.bytes;
        mIndex.erase(last.key);
        mLru.pop_back();
    }
    mLru.push_front(Entry{key, std::move(model), bytes});
    mIndex[key] = mLru.begin();
    mBytes += bytes;
}

} // namespace sparse
