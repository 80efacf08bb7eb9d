// The image codec module (image_codec.hpp): it loads on first use, and a missing or wrong module,
// or a bad image, is an error that names what is wrong.
#include "tessera/builder/image_codec.hpp"

#include <gtest/gtest.h>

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
    ASSERT_EQ(codec.decode("", png, "x.png", 65536, back, error), tessera::ImageCodec::Status::ok) << error;
    EXPECT_EQ(back.width, w);
    EXPECT_EQ(back.height, h);
    EXPECT_EQ(back.channels, 3);
    EXPECT_EQ(back.pixels, rgb);  // lossless
    // A side over the limit is refused before any pixel is read.
    EXPECT_EQ(codec.decode("", png, "x.png", 20, back, error), tessera::ImageCodec::Status::bad_size);
    EXPECT_EQ(error, "37x21");
    // Truncated: the header reads, the pixels do not.
    const std::vector<std::uint8_t> cut(png.begin(), png.begin() + std::ptrdiff_t(png.size() / 2));
    const auto status = codec.decode("", cut, "x.png", 65536, back, error);
    EXPECT_NE(status, tessera::ImageCodec::Status::ok);
    EXPECT_FALSE(error.empty());
    // Not an image at all.
    const std::vector<std::uint8_t> junk(100, 0x42);
    EXPECT_EQ(codec.decode("", junk, "x.png", 65536, back, error), tessera::ImageCodec::Status::unreadable);
    EXPECT_EQ(codec.decode("/nonexistent/texture.jpg", {}, "/nonexistent/texture.jpg", 65536, back, error),
              tessera::ImageCodec::Status::unreadable);
}
