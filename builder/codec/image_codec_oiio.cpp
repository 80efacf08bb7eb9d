// libtessera_image_codec.so: tessera::ImageCodec over OpenImageIO (see image_codec.hpp).
#include <memory>

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include "tessera/builder/image_codec.hpp"

namespace {

using tessera::ImageCodec;

ImageCodec::Status decode(const std::string& path, std::span<const std::uint8_t> bytes, const std::string& name, int max_side,
                          std::uint64_t max_bytes, tessera::DecodedImage& out, std::string& error) {
    error.clear();
    std::unique_ptr<OIIO::ImageInput> in;
    std::unique_ptr<OIIO::Filesystem::IOMemReader> reader;
    if (!bytes.empty()) {
        reader = std::make_unique<OIIO::Filesystem::IOMemReader>(const_cast<std::uint8_t*>(bytes.data()), bytes.size());
        in = OIIO::ImageInput::open(name, nullptr, reader.get());
    } else {
        in = OIIO::ImageInput::open(path);
    }
    if (!in) {
        error = OIIO::geterror();
        return ImageCodec::Status::unreadable;
    }
    const OIIO::ImageSpec& spec = in->spec();
    if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0 || spec.width > max_side || spec.height > max_side) {
        error = std::to_string(spec.width) + "x" + std::to_string(spec.height);
        return ImageCodec::Status::bad_size;
    }
    const int channels = spec.nchannels >= 3 ? 3 : 1;
    const std::uint64_t decoded = std::uint64_t(spec.width) * std::uint64_t(spec.height) * std::uint64_t(channels);
    if (decoded > max_bytes) {
        error = std::to_string(spec.width) + "x" + std::to_string(spec.height) + ": " + std::to_string(decoded >> 20) + " MB decoded";
        return ImageCodec::Status::too_large;
    }
    out.width = spec.width, out.height = spec.height, out.channels = channels;
    out.pixels.resize(decoded);
    if (!in->read_image(0, 0, 0, channels, OIIO::TypeDesc::UINT8, out.pixels.data())) {
        error = in->geterror();
        return ImageCodec::Status::corrupt;
    }
    if (in->has_error()) error = in->geterror();  // read past: libjpeg fills a truncated file's missing rows with grey
    return ImageCodec::Status::ok;
}

bool encode(const std::string& name, int width, int height, const std::uint8_t* rgb, const std::string& compression,
            bool progressive, std::vector<std::uint8_t>& out, std::string& error) {
    std::vector<unsigned char> bytes;
    OIIO::Filesystem::IOVecOutput proxy(bytes);
    auto writer = OIIO::ImageOutput::create(name);
    if (!writer) {
        error = "OpenImageIO has no writer for " + name + ": " + OIIO::geterror();
        return false;
    }
    OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
    spec.attribute("Compression", compression);
    if (progressive) spec.attribute("jpeg:progressive", 1);
    writer->set_ioproxy(&proxy);
    if (!writer->open(name, spec) || !writer->write_image(OIIO::TypeDesc::UINT8, rgb) || !writer->close()) {
        error = "encoding " + name + " failed: " + writer->geterror();
        return false;
    }
    out.assign(bytes.begin(), bytes.end());
    return true;
}

const ImageCodec codec{decode, encode};

}  // namespace

extern "C" __attribute__((visibility("default"))) const tessera::ImageCodec* tessera_image_codec() { return &codec; }
