// The image codec module (image_codec.hpp): it loads on first use, and a missing or wrong module,
// or a bad image, is an error that names what is wrong.
#include "tessera/builder/image_codec.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

std::string load_error(const std::vector<std::string>& paths) {
    try {
        tessera::load_image_codec(paths);
    } catch (const std::runtime_error& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST(ImageCodec, MissingOrWrongModuleIsAnErrorNamingEachPlaceTried) {
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / "image-codec-tests";
    fs::create_directories(dir);
    const fs::path not_a_module = dir / "libtessera_image_codec.so";
    std::ofstream(not_a_module) << "not an ELF file";
    const std::string missing = (dir / "nowhere" / "libtessera_image_codec.so").string();
    const std::string error = load_error({missing, not_a_module.string()});
    EXPECT_NE(error.find("cannot load the image codec module"), std::string::npos) << error;
    EXPECT_NE(error.find(missing), std::string::npos) << error;
    EXPECT_NE(error.find(not_a_module.string()), std::string::npos) << error;
    // A shared library that is not the module: found, but without its entry point.
    const std::string libc = "libc.so.6";
    EXPECT_NE(load_error({libc}).find("no tessera_image_codec in it"), std::string::npos);
}

TEST(ImageCodec, LoadsOnFirstUseAndRoundTripsPixels) {
    const tessera::ImageCodec& codec = tessera::image_codec();
    const int w = 37, h = 21;
    std::vector<std::uint8_t> rgb(std::size_t(w) * h * 3);
    for (std::size_t i = 0; i < rgb.size(); ++i) rgb[i] = std::uint8_t((i * 7) % 251);
    std::vector<std::uint8_t> png;
    std::string error;
    ASSERT_TRUE(codec.encode("x.png", w, h, rgb.data(), "zip:3", false, png, error)) << error;
    ASSERT_GT(png.size(), 8u);
    EXPECT_EQ(png[1], 'P');
    tessera::DecodedImage back;
    ASSERT_EQ(codec.decode("", png, "x.png", 65536, UINT64_MAX, back, error), tessera::ImageCodec::Status::ok) << error;
    EXPECT_EQ(back.width, w);
    EXPECT_EQ(back.height, h);
    EXPECT_EQ(back.channels, 3);
    EXPECT_EQ(back.pixels, rgb);  // lossless
    // A side over the limit is refused before any pixel is read.
    EXPECT_EQ(codec.decode("", png, "x.png", 20, UINT64_MAX, back, error), tessera::ImageCodec::Status::bad_size);
    EXPECT_EQ(error, "37x21");
    // Truncated: the header reads, the pixels do not.
    const std::vector<std::uint8_t> cut(png.begin(), png.begin() + std::ptrdiff_t(png.size() / 2));
    const auto status = codec.decode("", cut, "x.png", 65536, UINT64_MAX, back, error);
    EXPECT_NE(status, tessera::ImageCodec::Status::ok);
    EXPECT_FALSE(error.empty());
    // Not an image at all.
    const std::vector<std::uint8_t> junk(100, 0x42);
    EXPECT_EQ(codec.decode("", junk, "x.png", 65536, UINT64_MAX, back, error), tessera::ImageCodec::Status::unreadable);
    EXPECT_EQ(codec.decode("/nonexistent/texture.jpg", {}, "/nonexistent/texture.jpg", 65536, UINT64_MAX, back, error),
              tessera::ImageCodec::Status::unreadable);
}

// The header decides: an image whose pixels would not fit the budget is refused before a byte of
// them is allocated, whatever its file size (a JPEG header may claim 65500² in a few hundred bytes).
TEST(ImageCodec, TooLargeForTheBudgetIsRefusedFromTheHeader) {
    const tessera::ImageCodec& codec = tessera::image_codec();
    std::vector<std::uint8_t> rgb(64 * 48 * 3, 128), jpeg;
    std::string error;
    ASSERT_TRUE(codec.encode("x.jpg", 64, 48, rgb.data(), "jpeg:90", false, jpeg, error)) << error;
    tessera::DecodedImage out;
    EXPECT_EQ(codec.decode("", jpeg, "x.jpg", 65536, 64 * 48 * 3 - 1, out, error), tessera::ImageCodec::Status::too_large);
    EXPECT_EQ(error, "64x48: 0 MB decoded");
    EXPECT_TRUE(out.pixels.empty());
    ASSERT_EQ(codec.decode("", jpeg, "x.jpg", 65536, 64 * 48 * 3, out, error), tessera::ImageCodec::Status::ok) << error;
    EXPECT_EQ(out.channels, 3);
    EXPECT_TRUE(error.empty()) << error;
    // The frame header (SOF0) made to claim 65500 x 65500: 12 GB of pixels, from a 1 KB file.
    std::vector<std::uint8_t> claim = jpeg;
    std::size_t sof = 0;
    while (sof + 9 < claim.size() && !(claim[sof] == 0xFF && claim[sof + 1] == 0xC0)) ++sof;
    ASSERT_LT(sof + 9, claim.size());
    for (std::size_t at : {sof + 5, sof + 7}) claim[at] = 65500 >> 8, claim[at + 1] = 65500 & 0xFF;
    const auto start = std::chrono::steady_clock::now();
    EXPECT_EQ(codec.decode("", claim, "x.jpg", 65536, std::uint64_t(1) << 30, out, error), tessera::ImageCodec::Status::too_large);
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 1.0);
    EXPECT_EQ(error, "65500x65500: 12274 MB decoded");
    // Cut in half past its header: libjpeg reads what is there and says so; the caller hears of it.
    std::vector<std::uint8_t> noise(256 * 192 * 3), noisy;
    for (std::size_t i = 0; i < noise.size(); ++i) noise[i] = std::uint8_t((i * 2654435761u) >> 13);
    ASSERT_TRUE(codec.encode("n.jpg", 256, 192, noise.data(), "jpeg:90", false, noisy, error)) << error;
    const std::vector<std::uint8_t> half(noisy.begin(), noisy.begin() + std::ptrdiff_t(noisy.size() / 2));
    EXPECT_EQ(codec.decode("", half, "x.jpg", 65536, std::uint64_t(1) << 30, out, error), tessera::ImageCodec::Status::ok);
    EXPECT_FALSE(error.empty());
}
