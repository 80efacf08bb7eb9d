#include "tessera/builder/image_codec.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace tessera {

namespace {

const ImageCodec* load_codec() {
    constexpr const char* file = "libtessera_image_codec.so";
    std::vector<std::string> tried;
    if (const char* path = std::getenv("TESSERA_IMAGE_CODEC"); path && *path) tried.push_back(path);
    std::error_code ec;
    const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (!ec) tried.push_back((self.parent_path() / file).string());
#ifdef TESSERA_IMAGE_CODEC_PATH
    tried.push_back(TESSERA_IMAGE_CODEC_PATH);
#endif
    std::string errors;
    for (const std::string& path : tried) {
        if (void* module = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL)) {
            using Entry = const ImageCodec* (*)();
            if (auto entry = reinterpret_cast<Entry>(::dlsym(module, "tessera_image_codec"))) return entry();
        }
        const char* why = ::dlerror();
        errors += "\n  " + path + ": " + (why ? why : "no tessera_image_codec in it");
    }
    throw std::runtime_error(std::string("cannot load the image codec module ") + file + " (needed for textures):" + errors);
}

}  // namespace

const ImageCodec& image_codec() {
    static const ImageCodec* codec = load_codec();
    return *codec;
}

DecodedImage read_rgb_file(const std::string& path) {
    DecodedImage image;
    std::string error;
    if (image_codec().decode(path, {}, path, 65536, image, error) != ImageCodec::Status::ok)
        throw std::runtime_error("cannot read " + path + ": " + error);
    DecodedImage rgb{image.width, image.height, 3, std::vector<std::uint8_t>(std::size_t(image.width) * image.height * 3)};
    for (std::size_t i = 0, n = std::size_t(image.width) * image.height; i < n; ++i)
        for (int c = 0; c < 3; ++c) rgb.pixels[3 * i + c] = image.pixels[i * image.channels + (image.channels >= 3 ? c : 0)];
    return rgb;
}

void write_image_file(const std::string& path, int width, int height, const std::uint8_t* rgb, const std::string& compression) {
    std::vector<std::uint8_t> bytes;
    std::string error;
    if (!image_codec().encode(path, width, height, rgb, compression, false, bytes, error))
        throw std::runtime_error("cannot write " + path + ": " + error);
    const std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
        if (!out.flush()) throw std::runtime_error("cannot write " + tmp);
    }
    std::filesystem::rename(tmp, path);
}

}  // namespace tessera
