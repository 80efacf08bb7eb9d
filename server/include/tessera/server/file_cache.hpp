#pragma once
// What static file replies are made from, kept between requests: the files' validators, open
// descriptors and small bodies (FileCache), their gzip forms (GzipCache), and the inotify watch
// that tells when any of them may have changed (ChangeWatch).
#include <atomic>
#include <cstdint>
#include <ctime>
#include <filesystem>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <string>
#include <unordered_map>

namespace tessera::server {

// Small gzip results kept in memory, keyed by file and ETag; cleared whole when full.
class GzipCache {
public:
    std::shared_ptr<const std::string> get(const std::string& key, const std::string& etag);
    void put(const std::string& key, const std::string& etag, std::shared_ptr<const std::string> data);

private:
    static constexpr std::size_t kBudget = 64 * 1024 * 1024;
    struct Entry {
        std::string etag;
        std::shared_ptr<const std::string> data;
    };
    std::mutex mutex_;
    std::unordered_map<std::string, Entry> entries_;
    std::size_t bytes_ = 0;
};

// Tells, without a path lookup per request, whether any cached file may have changed: inotify
// watches each cached file and every folder above it up to its root, and any event advances a
// counter. generation() first applies what the kernel has queued
// (one ioctl(FIONREAD) when nothing is), so a change made before a request arrived is always
// seen. Folders on filesystems whose changes may come from other machines (NFS, SMB, FUSE …),
// where inotify reports nothing, are not watched.
class ChangeWatch {
public:
    ChangeWatch();
    ~ChangeWatch();
    ChangeWatch(const ChangeWatch&) = delete;
    ChangeWatch& operator=(const ChangeWatch&) = delete;

    std::uint64_t generation();
    // Watches `file` and the folders above it up to `root`; false if one cannot be (then the
    // caller checks the file on every request).
    bool watch(const std::filesystem::path& file, const std::filesystem::path& root);

private:
    int fd_ = -1;
    std::atomic<std::uint64_t> generation_{1};
    std::atomic<bool> draining_{false};
    std::mutex mutex_;
};

// What a static file's answer needs, kept per URL path: the resolved file, its validators, the
// file opened once and, for files up to kMemoryBytes, the bytes. A request checks that the file is
// unchanged (inode, size and mtime from a stat(2)) unless the ChangeWatch has reported nothing
// since the last check, so a rebuilt or replaced file is re-resolved and re-opened, never served
// stale.
struct CachedFile {
    CachedFile() = default;
    CachedFile(const CachedFile&) = delete;
    CachedFile& operator=(const CachedFile&) = delete;
    ~CachedFile();
    std::filesystem::path file;
    std::string cache_control, type, etag, last_modified;
    bool compressible = false;
    std::uint64_t size = 0;
    std::int64_t mtime_ns = 0;
    std::time_t mtime_s = 0;
    std::uint64_t inode = 0, device = 0;
    int fd = -1;                              // open for reading, O_CLOEXEC; closed with the entry
    bool watched = false;                     // it and its folders are in the ChangeWatch
    mutable std::atomic<std::uint64_t> checked_at{0};  // the watch's generation at the last check
    std::shared_ptr<const std::string> data;  // null for larger files (sent with sendfile)
    // The complete header block of the 200 reply (FileReply), keeping the connection or closing it.
    std::string head_keep_alive, head_close;
};

// Cleared whole when its bytes or its open files pass their budget; the open files are bounded by
// `max_entries` (each entry holds one).
class FileCache {
public:
    // Up to this size a file's bytes are kept and go out with the header in one sendmsg(2); larger
    // ones go with sendfile(2), which spares the copy into the socket (the demo cave's 60 KiB tiles:
    // 27.8 µs CPU per request, against 29.6 µs with every file up to 4 MiB kept, in one run).
    static constexpr std::size_t kMemoryBytes = 16 * 1024;
    explicit FileCache(std::size_t max_entries) : max_entries_(max_entries) {}
    std::shared_ptr<const CachedFile> get(const std::string& key);
    void put(const std::string& key, std::shared_ptr<const CachedFile> entry);

private:
    static constexpr std::size_t kBudget = 512 * 1024 * 1024;
    const std::size_t max_entries_;
    std::shared_mutex mutex_;
    std::unordered_map<std::string, std::shared_ptr<const CachedFile>> entries_;
    std::size_t bytes_ = 0;
};

}  // namespace tessera::server
