/// @file io/OutputFile.h
/// @brief Writes that cannot lose data: every output of sparse goes through an OutputFile.
///
/// An OutputFile claims its path when it is made: it refuses a path that is not a regular
/// file (a directory, a device, a FIFO, a socket, a symbolic link) and one that exists when
/// overwriting was not asked for, and takes an advisory lock (flock on ".NAME.lock" beside
/// it), so that a second writer of the same path fails at once with a clear error instead
/// of losing the first one's update. The bytes go to an unnamed file in the target's
/// folder (O_TMPFILE; a hidden ".NAME.tmpPID_N" where the file system has no unnamed
/// files). commit() checks every write, fsyncs the file, links it into place (no-clobber
/// without overwrite: an output that appeared meanwhile is never replaced), and fsyncs the
/// folder. Until commit() nothing is visible; a destroyed, uncommitted OutputFile leaves
/// nothing behind, and so does SIGINT, SIGTERM or SIGHUP once removeOutputsOnSignals() has
/// run. After SIGKILL an unnamed file vanishes with the process; what else a killed writer
/// leaves (its empty lock file; a named temporary where there are no unnamed files) is
/// removed by the next write into the same folder.
#pragma once

#include <cstddef>
#include <string>

namespace sparse::io {

class OutputFile
{
public:
    /// @throw IoError when @a path cannot be written (see above), naming why.
    OutputFile(const std::string& path, bool overwrite);
    ~OutputFile();
    OutputFile(const OutputFile&) = delete;
    OutputFile& operator=(const OutputFile&) = delete;

    /// The output's path, as given.
    const std::string& path() const { return mPath; }
    /// The open descriptor of the file being written.
    int fd() const { return mFd; }
    /// A path that opens the file being written, for libraries that write by name.
    std::string writePath() const;

    /// Write all of @a size bytes. @throw IoError (for example on a full disk).
    void write(const void* data, size_t size);
    /// Make the written file the output. @throw IoError; the output is then untouched.
    void commit();

private:
    void claimLock();
    void openTemporary();
    void release();

    std::string mPath, mDir, mName, mLockPath, mTmpPath;
    bool mOverwrite = false, mUnnamed = false, mCommitted = false;
    int mFd = -1, mLockFd = -1, mLockSlot = -1, mTmpSlot = -1;
};

/// @brief Check up front that @a path may be written (same rules as OutputFile, without
/// claiming it). @throw IoError.
void checkOutputPath(const std::string& path, bool overwrite);

/// Install handlers for SIGINT, SIGTERM and SIGHUP that remove the temporaries and lock
/// files of unfinished OutputFiles, then end the process as the signal would (tools call it).
void removeOutputsOnSignals();

} // namespace sparse::io
