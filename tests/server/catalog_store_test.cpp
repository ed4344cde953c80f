// The catalog record (catalog_record.hpp) and the --data-dir store (catalog_store.hpp) in
// process: records round-trip; every truncation, every flipped bit and every wrong header field
// is refused with its reason; the directory lays models and tombstones over a catalog and skips
// what it cannot trust.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/whole_model.hpp"
#include "core/catalog_record.hpp"
#include "core/catalog_store.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::server {
namespace {

namespace fs = std::filesystem;

ModelPtr tetrahedron(const std::string& id, CoefficientCache& cache) {
  auto solid = make_solid(chihat::test::make_tetrahedron({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}), id);
  EXPECT_TRUE(solid.ok());
  auto model = make_model(id, "a tetrahedron", std::move(*solid), cache, 4);
  EXPECT_TRUE(model.ok());
  return *model;
}

TEST(CatalogRecord, ModelsAndTombstonesRoundTrip) {
  CoefficientCache cache(CacheOptions{});
  const ModelPtr model = tetrahedron("tet", cache);
  const std::string bytes = encode_catalog_record(*model);
  auto record = decode_catalog_record(bytes, MeshLimits{});
  ASSERT_TRUE(record.ok()) << record.error().message;
  EXPECT_FALSE(record->deleted);
  EXPECT_EQ(record->id, "tet");
  EXPECT_EQ(record->name, "a tetrahedron");
  ASSERT_TRUE(record->frame.has_value());
  EXPECT_EQ(record->frame->centre(), model->source.frame.centre());
  EXPECT_EQ(record->frame->period(), model->source.frame.period());
  EXPECT_EQ(record->mesh.vertices, model->mesh->vertices);
  EXPECT_EQ(record->mesh.triangles, model->mesh->triangles);
  auto restored = model_from_record(std::move(*record), cache, 4);
  ASSERT_TRUE(restored.ok()) << restored.error().message;
  EXPECT_EQ((*restored)->source.content_hash, model->source.content_hash);

  auto tombstone = decode_catalog_record(encode_catalog_tombstone("gone"), MeshLimits{});
  ASSERT_TRUE(tombstone.ok());
  EXPECT_TRUE(tombstone->deleted);
  EXPECT_EQ(tombstone->id, "gone");
}

TEST(CatalogRecord, EveryTruncationAndEveryFlippedBitIsRefused) {
  CoefficientCache cache(CacheOptions{});
  const std::string bytes = encode_catalog_record(*tetrahedron("tet", cache));
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    auto r = decode_catalog_record(std::string_view(bytes).substr(0, n), MeshLimits{});
    ASSERT_FALSE(r.ok()) << n;
    EXPECT_EQ(r.error().code, ErrorCode::kParse);
  }
  EXPECT_FALSE(decode_catalog_record(bytes + "x", MeshLimits{}).ok());
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      std::string damaged = bytes;
      damaged[i] = static_cast<char>(damaged[i] ^ (1 << bit));
      ASSERT_FALSE(decode_catalog_record(damaged, MeshLimits{}).ok()) << "byte " << i << " bit " << bit;
    }
  }
  std::string other_version = bytes;
  other_version[8] = 2;
  EXPECT_NE(decode_catalog_record(other_version, MeshLimits{}).error().message.find("format version 2"),
            std::string::npos);
  MeshLimits small;
  small.max_triangles = 3;
  EXPECT_EQ(decode_catalog_record(bytes, small).error().code, ErrorCode::kLimit);
}

TEST(CatalogStore, WritesAreLaidOverTheCatalogAndDamagedFilesSkipped) {
  chihat::test::TempDir dir("chihat-catalog-store-");
  CoefficientCache cache(CacheOptions{});
  auto store = DirectoryCatalogStore::open(dir / "data");
  ASSERT_TRUE(store.ok()) << store.error().message;
  const ModelPtr kept = tetrahedron("kept", cache);
  EXPECT_EQ((*store)->store("kept", kept.get(), 0).outcome, WriteOutcome::kDone);
  EXPECT_EQ((*store)->store("gone", nullptr, 0).outcome, WriteOutcome::kDone);
  EXPECT_EQ((*store)->store("moved", tetrahedron("moved", cache).get(), 0).outcome, WriteOutcome::kDone);
  // A record under another id's file name is not trusted.
  fs::rename(dir / "data" / "moved.chm", dir / "data" / "elsewhere.chm");
  std::ofstream(dir / "data" / "kept.chm.tmp.12345") << "a temporary left by a writer that died";

  auto reopened = DirectoryCatalogStore::open(dir / "data");
  ASSERT_TRUE(reopened.ok());
  EXPECT_FALSE(fs::exists(dir / "data" / "kept.chm.tmp.12345"));
  const CatalogOverlay overlay = (*reopened)->load(MeshLimits{}, cache, 4);
  ASSERT_EQ(overlay.models.size(), 1u);
  EXPECT_EQ(overlay.models[0]->id, "kept");
  EXPECT_EQ(overlay.models[0]->source.content_hash, kept->source.content_hash);
  EXPECT_EQ(overlay.deleted, std::vector<std::string>{"gone"});
  ASSERT_EQ(overlay.skipped.size(), 1u);
  EXPECT_NE(overlay.skipped[0].reason.find("not of its file name"), std::string::npos);

  ModelCatalog catalog;
  catalog.put(tetrahedron("gone", cache));
  apply_overlay(catalog, overlay);
  EXPECT_EQ(catalog.find("gone"), nullptr);
  EXPECT_NE(catalog.find("kept"), nullptr);
}

TEST(CatalogStore, AnUnwritableDirectoryIsRefusedAtOpen) {
  chihat::test::TempDir dir("chihat-catalog-store-");
  std::ofstream(dir / "file") << "x";
  auto store = DirectoryCatalogStore::open(dir / "file" / "data");
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.error().code, ErrorCode::kIo);
}

TEST(ModelCatalogWrites, ConflictsAndNotFoundAreReportedWithoutChange) {
  CoefficientCache cache(CacheOptions{});
  ModelCatalog catalog;
  EXPECT_STREQ(catalog.durability(), "memory");
  const ModelPtr first = tetrahedron("m", cache);
  EXPECT_TRUE(catalog.write(first).created);
  const ModelPtr second = tetrahedron("m", cache);
  EXPECT_FALSE(catalog.write(second).created);
  // An edit built from `first` after `second` replaced it.
  EXPECT_EQ(catalog.write_replacement(first, tetrahedron("m", cache)).outcome, WriteOutcome::kConflict);
  EXPECT_EQ(catalog.find("m"), second);
  EXPECT_EQ(catalog.write_erase("absent").outcome, WriteOutcome::kNotFound);
  // A change from elsewhere applies only when newer than what the catalog has.
  const std::uint64_t now = catalog.revision("m");
  EXPECT_FALSE(catalog.apply("m", nullptr, now));
  EXPECT_TRUE(catalog.apply("m", nullptr, now + 1));
  EXPECT_EQ(catalog.find("m"), nullptr);
}

}  // namespace
}  // namespace chihat::server
