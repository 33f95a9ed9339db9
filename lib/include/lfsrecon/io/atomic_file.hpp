// Atomic file output: the content is written to a temporary file beside the target (same directory,
// unique name, so the final rename never crosses file systems) and renamed over the target only after
// every write, flush and close succeeded. On any failure the temporary is removed, the target (if it
// existed) is untouched, and Error(io) naming the path and the system's reason is thrown.
// Writes are buffered (1 MiB); a write of 64 KiB or more goes to the file directly from the caller's
// memory (no copy). Cost O(bytes). Thread-safety: one AtomicFileWriter per thread; distinct targets may
// be written concurrently.
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

namespace lfsrecon {

/// Buffered sink handed to the body of write_file_atomically. Not copyable.
class AtomicFileWriter {
 public:
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;
  ~AtomicFileWriter();

  /// Appends n bytes; throws Error(io) naming the target when the file system refuses.
  void write(const void* data, std::size_t n);
  void write(std::string_view text) { write(text.data(), text.size()); }
  /// Announces the final size. When the target does not exist yet, the temporary is allocated at that
  /// size in one step (fallocate): ext4 then skips its per-page delayed-allocation bookkeeping (about
  /// half the kernel time of a buffered write, measured), and a full disk is reported before any byte is
  /// written. When the target exists, nothing is allocated: a preallocated file replacing another one
  /// would bypass ext4's flush-before-replace (auto_da_alloc), so a crash could leave zeros instead of
  /// the old or the new content. If fewer bytes than announced are written, the file is cut to the
  /// bytes written. Throws Error(io) naming the target when the file system refuses the size (no space,
  /// file size limit); file systems without fallocate are written as without the hint.
  void expect_size(std::uint64_t bytes);
  /// The final target path (not the temporary).
  [[nodiscard]] const std::string& path() const noexcept { return target_; }

 private:
  friend void write_file_atomically(const std::string&, const std::function<void(AtomicFileWriter&)>&);
  AtomicFileWriter(std::string target, std::string temp, int fd);
  void flush_buffer();
  void write_all(const char* p, std::size_t n);  // ::write loop; throws Error(io)
  void finish();   // flush + close + rename; throws Error(io)
  void abandon() noexcept;  // close + unlink the temporary

  std::string target_, temp_;
  int fd_ = -1;
  std::unique_ptr<char[]> buffer_;
  std::size_t used_ = 0;
  std::uint64_t written_ = 0;      // bytes handed to ::write so far
  std::uint64_t allocated_ = 0;    // size set by expect_size's fallocate (0: none)
};

/// Creates a temporary beside `path`, calls body(writer), then renames the temporary to `path`.
/// Exceptions thrown by body propagate unchanged after the temporary is removed.
void write_file_atomically(const std::string& path, const std::function<void(AtomicFileWriter&)>& body);

/// Checks up front that `path` can be written: its directory exists and a file can be created there,
/// and `path` is not a directory. Throws Error(io) naming the path otherwise. Creates nothing lasting.
void check_writable(const std::string& path);

}  // namespace lfsrecon
