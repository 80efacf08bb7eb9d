// Image files (textures in, JPEG/PNG out) through OpenImageIO, in a module loaded on first use
// (libtessera_image_codec.so, beside tessera-build). OpenImageIO and the libraries it pulls in
// (OpenCV, FFmpeg, GStreamer, DCMTK and some 220 in all) took 0.3 s to load and bind at every start
// of tessera-build, with textures or without, and of every unit test process.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace tessera {

// 8 bits a channel, `channels` a pixel, rows top down.
struct DecodedImage {
    int width = 0, height = 0, channels = 0;
    std::vector<std::uint8_t> pixels;
};

struct ImageCodec {
    enum class Status { ok, unreadable, bad_size, too_large, corrupt };
    // Reads the file `path`, or `bytes` when they are not empty (the extension of `name` tells the
    // format), as 3 channels (RGB; alpha and extra channels dropped) or 1 (grey). From the header
    // alone, before any pixel is read: a side of 0 or over `max_side` is Status::bad_size, pixels
    // of more than `max_bytes` decoded are Status::too_large. `error` says what went wrong; on ok
    // it holds what the decoder read past (a truncated JPEG's missing rows), else it is empty.
    Status (*decode)(const std::string& path, std::span<const std::uint8_t> bytes, const std::string& name, int max_side,
                     std::uint64_t max_bytes, DecodedImage& out, std::string& error);
    // 3-channel pixels encoded as the extension of `name` says (".jpg", ".png"), with OpenImageIO's
    // "Compression" attribute (e.g. "jpeg:90", "zip:3"). False with `error` set where it fails.
    bool (*encode)(const std::string& name, int width, int height, const std::uint8_t* rgb, const std::string& compression,
                   bool progressive, std::vector<std::uint8_t>& out, std::string& error);
};

// The module, loaded once (thread-safe): $TESSERA_IMAGE_CODEC alone when it is set, else beside
// the running program, then where it was built. Throws std::runtime_error naming each place tried
// and why it failed.
const ImageCodec& image_codec();
// The same from the first of `paths` that loads (image_codec() without the search).
const ImageCodec& load_image_codec(std::span<const std::string> paths);

// The image's pixels as RGB: a grey image's one channel repeated, alpha and extra channels dropped.
std::vector<std::uint8_t> rgb_pixels(const DecodedImage& image);

// A file's pixels as RGB (a grey image's one channel repeated, alpha dropped); throws
// std::runtime_error naming the file where it cannot be read.
DecodedImage read_rgb_file(const std::string& path);

// Encodes as image_codec().encode does and writes `path` atomically (write_file_atomic).
void write_image_file(const std::string& path, int width, int height, const std::uint8_t* rgb, const std::string& compression);

}  // namespace tessera
