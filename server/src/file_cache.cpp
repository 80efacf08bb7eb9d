#include "tessera/server/file_cache.hpp"

#include <linux/magic.h>
#include <sys/inotify.h>
#include <sys/ioctl.h>
#include <sys/vfs.h>
#include <unistd.h>

namespace tessera::server {

namespace fs = std::filesystem;

ChangeWatch::ChangeWatch() : fd_(::inotify_init1(IN_NONBLOCK | IN_CLOEXEC)) {}

ChangeWatch::~ChangeWatch() {
    if (fd_ >= 0) ::close(fd_);
}

std::uint64_t ChangeWatch::generation() {
    int pending = 0;
    if (fd_ < 0 || (::ioctl(fd_, FIONREAD, &pending) == 0 && pending == 0 && !draining_)) return generation_;
    // Whoever finds events drains them and then advances the counter; a request meanwhile finds
    // the queue empty but `draining_` set, and waits here for the new count.
    std::lock_guard lock(mutex_);
    draining_ = true;
    alignas(inotify_event) char events[16 * 1024];
    while (::read(fd_, events, sizeof events) > 0) {
    }
    ++generation_;
    draining_ = false;
    return generation_;
}

bool ChangeWatch::watch(const fs::path& file, const fs::path& root) {
    if (fd_ < 0) return false;
    constexpr std::uint32_t kChanges = IN_MODIFY | IN_ATTRIB | IN_CLOSE_WRITE | IN_MOVED_FROM | IN_MOVED_TO | IN_CREATE |
                                       IN_DELETE | IN_DELETE_SELF | IN_MOVE_SELF;
    // The file itself too: a write through another hard link is reported only to its own watch.
    for (auto path = file;; path = path.parent_path()) {
        struct statfs fs {};
        if (::statfs(path.c_str(), &fs) != 0) return false;
        switch (static_cast<unsigned long>(fs.f_type)) {
            case EXT4_SUPER_MAGIC: case XFS_SUPER_MAGIC: case BTRFS_SUPER_MAGIC: case TMPFS_MAGIC:
            case RAMFS_MAGIC: case F2FS_SUPER_MAGIC: case OVERLAYFS_SUPER_MAGIC: break;
            default: return false;
        }
        if (::inotify_add_watch(fd_, path.c_str(), kChanges) < 0) return false;
        if (path == root || !path.has_relative_path()) return true;
    }
}

CachedFile::~CachedFile() {
    if (fd >= 0) ::close(fd);
}

std::shared_ptr<const std::string> GzipCache::get(const std::string& key, const std::string& etag) {
    std::lock_guard lock(mutex_);
    auto it = entries_.find(key);
    if (it == entries_.end() || it->second.etag != etag) return nullptr;
    return it->second.data;
}

void GzipCache::put(const std::string& key, const std::string& etag, std::shared_ptr<const std::string> data) {
    if (data->size() > kBudget / 16) return;
    std::lock_guard lock(mutex_);
    if (auto it = entries_.find(key); it != entries_.end()) {
        bytes_ -= it->second.data->size();
        entries_.erase(it);
    }
    if (bytes_ + data->size() > kBudget) {
        entries_.clear();
        bytes_ = 0;
    }
    bytes_ += data->size();
    entries_[key] = Entry{etag, std::move(data)};
}

std::shared_ptr<const CachedFile> FileCache::get(const std::string& key) {
    std::shared_lock lock(mutex_);
    auto it = entries_.find(key);
    return it == entries_.end() ? nullptr : it->second;
}

void FileCache::put(const std::string& key, std::shared_ptr<const CachedFile> entry) {
    const auto bytes = entry->data ? entry->data->size() : 0;
    std::unique_lock lock(mutex_);
    if (auto it = entries_.find(key); it != entries_.end()) {
        bytes_ -= it->second->data ? it->second->data->size() : 0;
        entries_.erase(it);
    }
    if (bytes_ + bytes > kBudget || entries_.size() >= max_entries_) {
        entries_.clear();
        bytes_ = 0;
    }
    bytes_ += bytes;
    entries_.emplace(key, std::move(entry));
}

}  // namespace tessera::server
