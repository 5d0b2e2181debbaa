/// @file Camera.h
/// @brief Pinhole and orthographic cameras in world space (LPS, mm).
#pragma once

#include <openvdb/openvdb.h>

#include <string>

namespace sparse {

/// @brief A camera: eye, look-at point and up vector in world space, a vertical field of view
/// (perspective) or a vertical view height in mm (orthographic), and the image size.
///
/// Pixel (0, 0) is the top-left corner of the image; rays go through pixel centres.
/// Thread safety: const members are safe to call concurrently.
class Camera
{
public:
    enum class Projection { Perspective, Orthographic };

    Camera() = default;

    /// @brief Look from @a eye at @a target with @a up roughly upwards.
    /// @throw ValueError if eye == target or up is parallel to the view direction.
    static Camera lookAt(const openvdb::Vec3d& eye, const openvdb::Vec3d& target,
                         const openvdb::Vec3d& up);

    /// @brief Orbit about @a centre: azimuth 0 looks from anterior to posterior (from -y,
    /// LPS), positive azimuth turns towards the patient's left (+x); elevation lifts the eye
    /// towards superior (+z). Angles in degrees, distance in mm. Up is +z (superior) unless
    /// the view is straight up or down, where it is -y (anterior).
    static Camera orbit(const openvdb::Vec3d& centre, double azimuthDeg, double elevationDeg,
                        double distance);

    /// @brief A named medical view of a region centred at @a centre: "anterior", "posterior",
    /// "left", "right", "superior", "inferior" (the side the viewer stands on).
    /// @throw ValueError for another name, listing the valid ones.
    static Camera namedView(const std::string& name, const openvdb::Vec3d& centre, double distance);

    void setImageSize(int width, int height);
    /// Perspective with a vertical field of view in degrees (0 < fov < 180).
    void setPerspective(double fovDeg);
    /// Orthographic with a vertical view height in mm.
    void setOrthographic(double heightMm);

    int width() const { return mWidth; }
    int height() const { return mHeight; }
    Projection projection() const { return mProjection; }
    const openvdb::Vec3d& eye() const { return mEye; }
    const openvdb::Vec3d& forward() const { return mForward; }
    const openvdb::Vec3d& up() const { return mUp; }
    const openvdb::Vec3d& right() const { return mRight; }
    double fovDeg() const { return mFovDeg; }
    double orthoHeight() const { return mOrthoHeight; }

    /// @brief World-space ray through the image point (x, y) in pixels (pixel centres at
    /// +0.5): origin and unit direction.
    void ray(double x, double y, openvdb::Vec3d& origin, openvdb::Vec3d& direction) const;

    /// @brief Project a world point to image coordinates (pixels, same convention as ray());
    /// returns false if the point is behind the camera.
    bool project(const openvdb::Vec3d& world, double& x, double& y) const;

    /// @throw ValueError for a non-positive image size or field of view.
    void validate() const;

private:
    openvdb::Vec3d mEye{0, -500, 0}, mForward{0, 1, 0}, mUp{0, 0, 1}, mRight{1, 0, 0};
    Projection mProjection = Projection::Perspective;
    double mFovDeg = 30.0;
    double mTanHalfFov = 0.2679491924311227;  ///< tan(mFovDeg / 2), kept for ray()
    double mOrthoHeight = 250.0;
    int mWidth = 512, mHeight = 512;
};

} // namespace sparse
