#include <sparse/Exceptions.h>
#include <sparse/io/OutputFile.h>

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

namespace fs = std::filesystem;

namespace sparse::io {

namespace {

std::string errorText(int err) { return std::strerror(err); }

/// Paths to remove when a signal ends the process: fixed slots, so the handler only reads
/// memory and calls unlink (both async-signal-safe).
constexpr int kSlots = 64;
constexpr size_t kSlotPath = 4096;
char gSlotPath[kSlots][kSlotPath];
std::atomic<int> gSlotUsed[kSlots];

int registerPath(const std::string& path)
{
    if (path.size() >= kSlotPath) return -1;
    for (int i = 0; i < kSlots; ++i) {
        int expected = 0;
        if (gSlotUsed[i].compare_exchange_strong(expected, 2)) {  // 2: being filled
            std::memcpy(gSlotPath[i], path.c_str(), path.size() + 1);
            gSlotUsed[i].store(1);
            return i;
        }
    }
    return -1;  // more than kSlots outputs at once: this one is not removed on a signal
}

void unregisterPath(int& slot)
{
    if (slot >= 0) gSlotUsed[slot].store(0);
    slot = -1;
}

extern "C" void removeOnSignal(int sig)
{
    for (int i = 0; i < kSlots; ++i) {
        if (gSlotUsed[i].load() == 1) ::unlink(gSlotPath[i]);
    }
    ::signal(sig, SIG_DFL);
    ::raise(sig);
}

struct Target
{
    std::string dir, name;
};

Target splitTarget(const std::string& path)
{
    const fs::path p(path);
    if (p.filename().empty() || p.filename() == "." || p.filename() == "..") {
        throw IoError(path + ": expected a file name, got a folder");
    }
    return {p.has_parent_path() ? p.parent_path().string() : std::string("."), p.filename().string()};
}

/// Names of this output's temporaries: ".NAME.tmpPID_N".
std::string temporaryPrefix(const std::string& name) { return "." + name + ".tmp"; }

/// @brief Remove what killed writers left in @a dir: the named temporaries of this output
/// whose process no longer runs, and any ".NAME.lock" that nobody holds (a SIGKILL leaves
/// an empty one). A lock is removed only while we hold it and the path still names it, so
/// a writer that opened it meanwhile sees the change and takes a fresh one.
void removeStaleFiles(const std::string& dir, const std::string& ownLock)
{
    DIR* d = ::opendir(dir.c_str());
    if (!d) return;
    while (const dirent* e = ::readdir(d)) {
        const std::string entry = e->d_name, path = dir + "/" + entry;
        const size_t tmp = entry.rfind(".tmp");
        if (!entry.empty() && entry[0] == '.' && tmp != std::string::npos && tmp > 0) {
            char* end = nullptr;
            const long pid = std::strtol(entry.c_str() + tmp + 4, &end, 10);
            if (end && *end == '_' && pid > 0 && pid != ::getpid() && ::kill(pid_t(pid), 0) == -1 && errno == ESRCH) {
                ::unlink(path.c_str());
            }
            continue;
        }
        if (entry.size() < 7 || entry[0] != '.' || entry.compare(entry.size() - 5, 5, ".lock") != 0 || path == ownLock) {
            continue;
        }
        const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
        if (fd < 0) continue;
        struct stat a {}, b {};
        if (::flock(fd, LOCK_EX | LOCK_NB) == 0 && ::fstat(fd, &a) == 0 && S_ISREG(a.st_mode) && a.st_size == 0
            && ::stat(path.c_str(), &b) == 0 && a.st_ino == b.st_ino && a.st_dev == b.st_dev) {
            ::unlink(path.c_str());
        }
        ::close(fd);
    }
    ::closedir(d);
}

/// A no-clobber link found the output already there.
[[noreturn]] void throwAppeared(const std::string& path)
{
    throw IoError(path + ": the output appeared while this process ran; nothing was written (use --force to overwrite it)");
}

} // namespace

void checkOutputPath(const std::string& path, bool overwrite)
{
    const Target t = splitTarget(path);
    struct stat st {};
    if (::lstat(path.c_str(), &st) == 0) {
        if (S_ISDIR(st.st_mode)) throw IoError(path + ": is a folder, expected a file name");
        if (S_ISLNK(st.st_mode)) {
            throw IoError(path + ": is a symbolic link: refusing to replace it; write to the file it names");
        }
        if (!S_ISREG(st.st_mode)) {
            throw IoError(path + ": is not a regular file (a device, FIFO or socket): refusing to write over it");
        }
        if (!overwrite) throw IoError(path + ": output exists; use --force to overwrite it");
    } else if (errno != ENOENT) {
        throw IoError(path + ": cannot check the output: " + errorText(errno));
    }
    struct stat dst {};
    if (::stat(t.dir.c_str(), &dst) != 0 || !S_ISDIR(dst.st_mode)) {
        throw IoError(path + ": the folder " + t.dir + " does not exist");
    }
    if (::access(t.dir.c_str(), W_OK) != 0) throw IoError(path + ": the folder " + t.dir + " is not writable");
}

OutputFile::OutputFile(const std::string& path, bool overwrite)
    : mPath(path), mOverwrite(overwrite)
{
    checkOutputPath(path, overwrite);
    const Target t = splitTarget(path);
    mDir = t.dir;
    mName = t.name;
    claimLock();
    try {
        checkOutputPath(path, overwrite);  // again under the lock: another writer may have finished
        removeStaleFiles(mDir, mLockPath);
        openTemporary();
    } catch (...) {
        release();
        throw;
    }
}

OutputFile::~OutputFile() { release(); }

void OutputFile::claimLock()
{
    mLockPath = mDir + "/." + mName + ".lock";
    for (int attempt = 0; attempt < 8; ++attempt) {
        const int fd = ::open(mLockPath.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
        if (fd < 0) throw IoError(path() + ": cannot create the lock file " + mLockPath + ": " + errorText(errno));
        if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
            const int err = errno;
            ::close(fd);
            if (err == EWOULDBLOCK) {
                throw IoError(path() + ": another process is writing this output (it holds " + mLockPath
                    + "); nothing was written: try again when it has finished");
            }
            throw IoError(path() + ": cannot lock " + mLockPath + ": " + errorText(err));
        }
        // The holder before us may have removed the lock file after we opened it: the lock
        // counts only while the path still names the file we locked.
        struct stat a {}, b {};
        if (::fstat(fd, &a) == 0 && ::stat(mLockPath.c_str(), &b) == 0 && a.st_ino == b.st_ino
            && a.st_dev == b.st_dev) {
            mLockFd = fd;
            mLockSlot = registerPath(mLockPath);
            return;
        }
        ::close(fd);
    }
    throw IoError(path() + ": cannot lock " + mLockPath + ": it keeps being replaced");
}

void OutputFile::openTemporary()
{
#ifdef O_TMPFILE
    mFd = ::open(mDir.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0666);
    if (mFd >= 0) {
        mUnnamed = true;
        return;
    }
#endif
    static std::atomic<unsigned> counter{0};
    mTmpPath = mDir + "/" + temporaryPrefix(mName) + std::to_string(::getpid()) + "_" + std::to_string(counter++);
    mTmpSlot = registerPath(mTmpPath);
    mFd = ::open(mTmpPath.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (mFd < 0) {
        const int err = errno;
        unregisterPath(mTmpSlot);
        throw IoError(path() + ": cannot create a file in " + mDir + ": " + errorText(err));
    }
}

std::string OutputFile::writePath() const
{
    return mUnnamed ? "/proc/self/fd/" + std::to_string(mFd) : mTmpPath;
}

void OutputFile::write(const void* data, size_t size)
{
    const char* p = static_cast<const char*>(data);
    while (size > 0) {
        const ssize_t n = ::write(mFd, p, size);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) throw IoError(path() + ": cannot write: " + errorText(n < 0 ? errno : ENOSPC));
        p += n;
        size -= size_t(n);
    }
}

void OutputFile::commit()
{
    if (mCommitted) throw IoError(path() + ": already written");
    if (::fsync(mFd) != 0) throw IoError(path() + ": cannot write: " + errorText(errno));
    // Never replace something that became a non-regular file meanwhile.
    checkOutputPath(path(), true);
    std::string linked;  // a name of the written file that must become the output
    if (mUnnamed) {
        const std::string proc = writePath();
        if (!mOverwrite) {
            if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, path().c_str(), AT_SYMLINK_FOLLOW) != 0) {
                const int err = errno;
                if (err == EEXIST) {
                    throwAppeared(path());
                }
                throw IoError(path() + ": cannot move the written file into place: " + errorText(err));
            }
        } else {
            static std::atomic<unsigned> counter{0};
            linked = mDir + "/" + temporaryPrefix(mName) + std::to_string(::getpid()) + "_l" + std::to_string(counter++);
            mTmpSlot = registerPath(linked);
            if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, linked.c_str(), AT_SYMLINK_FOLLOW) != 0) {
                const int err = errno;
                unregisterPath(mTmpSlot);
                throw IoError(path() + ": cannot move the written file into place: " + errorText(err));
            }
            mTmpPath = linked;
        }
    }
    if (!mTmpPath.empty()) {
        const bool ok = mOverwrite ? ::rename(mTmpPath.c_str(), path().c_str()) == 0
                                   : ::link(mTmpPath.c_str(), path().c_str()) == 0;
        const int err = errno;
        if (!ok) {
            if (err == EEXIST) {
                throwAppeared(path());
            }
            throw IoError(path() + ": cannot move the written file into place: " + errorText(err));
        }
        if (!mOverwrite) ::unlink(mTmpPath.c_str());
        unregisterPath(mTmpSlot);
        mTmpPath.clear();
    }
    mCommitted = true;
    const int fd = mFd;
    mFd = -1;
    if (::close(fd) != 0) throw IoError(path() + ": cannot write: " + errorText(errno));
    const int dirFd = ::open(mDir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dirFd >= 0) {
        const int rc = ::fsync(dirFd);
        ::close(dirFd);
        if (rc != 0 && errno != EINVAL) throw IoError(path() + ": cannot sync its folder: " + errorText(errno));
    }
    release();
}

void OutputFile::release()
{
    if (mFd >= 0) ::close(mFd);
    mFd = -1;
    if (!mTmpPath.empty()) ::unlink(mTmpPath.c_str());
    mTmpPath.clear();
    unregisterPath(mTmpSlot);
    if (mLockFd >= 0) {
        ::unlink(mLockPath.c_str());  // while still locked: the next writer's inode check sees it
        ::close(mLockFd);
        mLockFd = -1;
    }
    unregisterPath(mLockSlot);
}

void removeOutputsOnSignals()
{
    static std::atomic<bool> installed{false};
    if (installed.exchange(true)) return;
    for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
        struct sigaction sa {};
        sa.sa_handler = removeOnSignal;
        sigemptyset(&sa.sa_mask);
        sa.sa_flags = SA_RESETHAND;
        ::sigaction(sig, &sa, nullptr);
    }
}

} // namespace sparse::io
