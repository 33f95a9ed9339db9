// File-system side of the io stage: whole-file reading (one read() into an uninitialised buffer,
// sized by fstat) and atomic output (temporary beside the target, checked write/close, rename).
// Every system-call failure becomes Error(io) naming the path and strerror(errno).
// Thread-safety: reentrant; the temporary-name counter is atomic.
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <limits>
#include <string>

#include "io_detail.hpp"
#include "lfsrecon/io/atomic_file.hpp"

namespace lfsrecon {
namespace {

std::string sys_reason() { return std::strerror(errno); }

/// Directory part of a path ("." when there is none), used to place temporaries beside targets.
std::string parent_dir(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

std::string base_name(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

/// Creates a fresh file beside `target` (O_EXCL, mode 0666 & ~umask) and returns its fd; -1 on error.
int create_temp_beside(const std::string& target, std::string& temp_path) {
  static std::atomic<unsigned long> counter{0};
  const std::string dir = parent_dir(target);
  const std::string stem = dir + "/." + base_name(target) + ".tmp-" + std::to_string(::getpid()) + "-";
  for (int attempt = 0; attempt < 64; ++attempt) {
    const auto tick = static_cast<unsigned long>(std::chrono::steady_clock::now().time_since_epoch().count());
    temp_path = stem + std::to_string(counter.fetch_add(1)) + "-" + std::to_string(tick % 1000000007ul);
    const int fd = ::open(temp_path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0 || errno != EEXIST) return fd;
  }
  errno = EEXIST;
  return -1;
}

constexpr std::size_t kBufferSize = std::size_t{1} << 20;
constexpr std::size_t kDirectWrite = std::size_t{64} << 10;  // writes at least this large skip the buffer

}  // namespace

namespace detail {

FileBytes read_file_bytes(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail(ErrorCode::io, path + ": cannot open: " + sys_reason());
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) fail(ErrorCode::io, path + ": cannot stat: " + sys_reason());
  if (S_ISDIR(st.st_mode)) fail(ErrorCode::io, path + ": is a directory, expected a file");
  FileBytes out;
  // Regular files: one read of the announced size. Pipes and devices: grow until end of file.
  // (mmap was measured slower here: mapping costs more page-table work than one copying read.)
  std::size_t capacity = S_ISREG(st.st_mode) ? static_cast<std::size_t>(st.st_size) : std::size_t{1} << 16;
  out.data = std::make_unique_for_overwrite<char[]>(capacity + 1);
  for (;;) {
    if (out.size == capacity) {
      if (S_ISREG(st.st_mode)) {
        // The file may have grown since fstat: probe one byte, then keep growing if needed.
        char probe;
        const ssize_t r = ::read(fd, &probe, 1);
        if (r == 0) break;
        if (r < 0) {
          if (errno == EINTR) continue;
          fail(ErrorCode::io, path + ": read error: " + sys_reason());
        }
        out.data[out.size++] = probe;
      }
      const std::size_t bigger = capacity * 2 + 1;
      auto grown = std::make_unique_for_overwrite<char[]>(bigger + 1);
      std::memcpy(grown.get(), out.data.get(), out.size);
      out.data = std::move(grown);
      capacity = bigger;
    }
    const ssize_t r = ::read(fd, out.data.get() + out.size, capacity - out.size);
    if (r == 0) break;
    if (r < 0) {
      if (errno == EINTR) continue;
      fail(ErrorCode::io, path + ": read error: " + sys_reason());
    }
    out.size += static_cast<std::size_t>(r);
  }
  return out;
}

}  // namespace detail

AtomicFileWriter::AtomicFileWriter(std::string target, std::string temp, int fd)
    : target_(std::move(target)), temp_(std::move(temp)), fd_(fd),
      buffer_(std::make_unique_for_overwrite<char[]>(kBufferSize)) {}

AtomicFileWriter::~AtomicFileWriter() { abandon(); }

void AtomicFileWriter::write(const void* data, std::size_t n) {
  const char* p = static_cast<const char*>(data);
  if (fd_ < 0) detail::fail(ErrorCode::io, "cannot write '" + target_ + "': the file is already closed");
  if (n >= kDirectWrite) {
    // A large block goes to the kernel straight from the caller's memory: copying it into the buffer
    // first cost a second pass over every byte (6% of a binary PLY write's cycles, perf).
    flush_buffer();
    write_all(p, n);
    return;
  }
  while (n > 0) {
    if (used_ == kBufferSize) flush_buffer();
    const std::size_t take = n < kBufferSize - used_ ? n : kBufferSize - used_;
    std::memcpy(buffer_.get() + used_, p, take);
    used_ += take;
    p += take;
    n -= take;
  }
}

void AtomicFileWriter::expect_size(std::uint64_t bytes) {
  if (fd_ < 0) detail::fail(ErrorCode::io, "cannot write '" + target_ + "': the file is already closed");
  if (bytes <= written_ + used_ || allocated_ != 0) return;
  // Replacing an existing target: leave allocation to the file system (see the header: ext4 flushes a
  // delayed-allocation file before it replaces another one, which keeps old-or-new across a crash).
  struct stat st {};
  if (::stat(target_.c_str(), &st) == 0) return;
  if (bytes > static_cast<std::uint64_t>(std::numeric_limits<off_t>::max()))
    detail::fail(ErrorCode::io, "cannot write '" + target_ + "': " + std::to_string(bytes) + " bytes exceed the file size limit");
  // fallocate, not posix_fallocate: glibc emulates the latter by writing zeros where the file system
  // has no fallocate, which would double the bytes written.
  int r;
  do r = ::fallocate(fd_, 0, 0, static_cast<off_t>(bytes));
  while (r != 0 && errno == EINTR);
  if (r == 0) {
    allocated_ = bytes;
    return;
  }
  if (errno == ENOSPC || errno == EFBIG || errno == EDQUOT || errno == EIO)
    detail::fail(ErrorCode::io, "cannot write '" + target_ + "': cannot allocate " + std::to_string(bytes) +
                                    " bytes: " + sys_reason());
  // EOPNOTSUPP, ENOSYS, EINVAL...: no preallocation on this file system; the writes allocate as usual.
}

void AtomicFileWriter::flush_buffer() {
  write_all(buffer_.get(), used_);
  used_ = 0;
}

void AtomicFileWriter::write_all(const char* p, std::size_t n) {
  std::size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd_, p + done, n - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      detail::fail(ErrorCode::io, "cannot write '" + target_ + "': " + sys_reason());
    }
    if (w == 0) {
      errno = ENOSPC;
      detail::fail(ErrorCode::io, "cannot write '" + target_ + "': " + sys_reason());
    }
    done += static_cast<std::size_t>(w);
  }
  written_ += n;
}

void AtomicFileWriter::finish() {
  flush_buffer();
  // Fewer bytes than expect_size announced: drop the preallocated tail so the file holds what was written.
  if (allocated_ > written_) {
    int r;
    do r = ::ftruncate(fd_, static_cast<off_t>(written_));
    while (r != 0 && errno == EINTR);
    if (r != 0) detail::fail(ErrorCode::io, "cannot write '" + target_ + "': cannot set the final size: " + sys_reason());
  }
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0) {
    const std::string reason = sys_reason();
    ::unlink(temp_.c_str());
    detail::fail(ErrorCode::io, "cannot write '" + target_ + "': close failed: " + reason);
  }
  if (::rename(temp_.c_str(), target_.c_str()) != 0) {
    const std::string reason = sys_reason();
    ::unlink(temp_.c_str());
    detail::fail(ErrorCode::io, "cannot write '" + target_ + "': rename failed: " + reason);
  }
}

void AtomicFileWriter::abandon() noexcept {
  if (fd_ < 0) return;
  ::close(fd_);
  fd_ = -1;
  ::unlink(temp_.c_str());
}

void write_file_atomically(const std::string& path, const std::function<void(AtomicFileWriter&)>& body) {
  if (path.empty()) detail::fail(ErrorCode::io, "cannot write '': empty output path");
  std::string temp;
  const int fd = create_temp_beside(path, temp);
  if (fd < 0)
    detail::fail(ErrorCode::io, "cannot write '" + path + "': cannot create a file in '" + parent_dir(path) +
                                    "': " + sys_reason());
  AtomicFileWriter out(path, temp, fd);
  body(out);  // on an exception the destructor removes the temporary
  out.finish();
}

void check_writable(const std::string& path) {
  if (path.empty()) detail::fail(ErrorCode::io, "cannot write '': empty output path");
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode))
    detail::fail(ErrorCode::io, "cannot write '" + path + "': it is a directory");
  const std::string dir = parent_dir(path);
  if (::stat(dir.c_str(), &st) != 0)
    detail::fail(ErrorCode::io, "cannot write '" + path + "': directory '" + dir + "': " + sys_reason());
  if (!S_ISDIR(st.st_mode)) detail::fail(ErrorCode::io, "cannot write '" + path + "': '" + dir + "' is not a directory");
  std::string temp;
  const int fd = create_temp_beside(path, temp);
  if (fd < 0)
    detail::fail(ErrorCode::io, "cannot write '" + path + "': cannot create a file in '" + dir + "': " + sys_reason());
  ::close(fd);
  ::unlink(temp.c_str());
}

}  // namespace lfsrecon
