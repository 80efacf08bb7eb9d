#include "tessera/builder/image_codec.hpp"
#include "tessera/tileset.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <stdexcept>

namespace tessera {

const ImageCodec& load_image_codec(std::span<const std::string> paths) {
    std::string errors;
    for (const std::string& path : paths) {
        if (void* module = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL)) {
            using Entry = const ImageCodec* (*)();
            if (auto entry = reinterpret_cast<Entry>(::dlsym(module, "tessera_image_codec"))) return *entry();
            errors += "\n  " + path + ": no tessera_image_codec in it";
            ::dlclose(module);
            continue;
        }
        const char* why = ::dlerror();
        errors += "\n  " + path + ": " + (why ? why : "cannot be loaded");
    }
    throw std::runtime_error("cannot load the image codec module libtessera_image_codec.so (needed to read and write images):" +
                             (errors.empty() ? std::string(" nowhere to look") : errors));
}

namespace {

// $TESSERA_IMAGE_CODEC alone when it is set; else beside the running program, then where it was built.
std::vector<std::string> codec_paths() {
    if (const char* path = std::getenv("TESSERA_IMAGE_CODEC"); path && *path) return {path};
    std::vector<std::string> paths;
    std::error_code ec;
    const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (!ec) paths.push_back((self.parent_path() / "libtessera_image_codec.so").string());
#ifdef TESSERA_IMAGE_CODEC_PATH
    if (std::find(paths.begin(), paths.end(), TESSERA_IMAGE_CODEC_PATH) == paths.end()) paths.push_back(TESSERA_IMAGE_CODEC_PATH);
#endif
    return paths;
}

}  // namespace

const ImageCodec& image_codec() {
    static const ImageCodec& codec = load_image_codec(codec_paths());
    return codec;
}

std::vector<std::uint8_t> rgb_pixels(const DecodedImage& image) {
    std::vector<std::uint8_t> rgb(std::size_t(image.width) * std::size_t(image.height) * 3);
    const int nc = image.channels;
    for (std::size_t i = 0, n = rgb.size() / 3; i < n; ++i)
        for (int c = 0; c < 3; ++c) rgb[3 * i + std::size_t(c)] = image.pixels[i * std::size_t(nc) + std::size_t(nc >= 3 ? c : 0)];
    return rgb;
}

DecodedImage read_rgb_file(const std::string& path) {
    DecodedImage image;
    std::string error;
    if (image_codec().decode(path, {}, path, 65536, std::numeric_limits<std::uint64_t>::max(), image, error) != ImageCodec::Status::ok)
        throw std::runtime_error("cannot read " + path + ": " + error);
    return {image.width, image.height, 3, image.channels == 3 ? std::move(image.pixels) : rgb_pixels(image)};
}

void write_image_file(const std::string& path, int width, int height, const std::uint8_t* rgb, const std::string& compression) {
    std::vector<std::uint8_t> bytes;
    std::string error;
    if (!image_codec().encode(path, width, height, rgb, compression, false, bytes, error))
        throw std::runtime_error("cannot write " + path + ": " + error);
    write_file_atomic(path, bytes);
}

}  // namespace tessera
