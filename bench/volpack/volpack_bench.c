/* volpack_bench: Debian's VolPack (Lacroute's shear-warp) on an 8-bit volume, a camera orbit,
 * ms per frame; the peer of sparse's shearwarp in bench/shearwarp_vs_volpack.py.
 *
 *   volpack_bench RAW XLEN YLEN ZLEN classified|raw [SIZE FRAMES ELEVATION OUT.ppm]
 *
 * RAW: XLEN*YLEN*ZLEN bytes, x fastest. The classification is a piecewise-linear opacity of
 * density only (the gradient table is 1 everywhere) with sparse's mr-skin preset's points
 * (0 at 12 %, 0.5 at 25 %, 0.9 at 100 % of the range); shading is VolPack's lookup shader on
 * its precomputed normals, one directional light, one Phong material. "classified" renders a
 * volume classified once (vpClassifyVolume, its three run-length-encoded copies; timed as
 * setup) with vpRenderClassifiedVolume; "raw" classifies on the fly with vpRenderRawVolume
 * through a min-max octree (VolPack's own acceleration of that path). Frames orbit about the
 * volume's z axis (superior, for an MNI scan) as sparse_bench's orbit does, at ELEVATION
 * degrees (checked at 0); each frame's time includes vpShadeTable (the view moves). Prints one JSON line; writes the first frame to OUT.ppm. */
#include <volpack.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    short normal;
    unsigned char density;
    unsigned char gradient;
} Voxel;

#define NORMAL_FIELD 0
#define DENSITY_FIELD 1
#define GRADIENT_FIELD 2
#define DENSITY_PARAM 0
#define GRADIENT_PARAM 1

static double now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return 1e3 * (double)t.tv_sec + 1e-6 * (double)t.tv_nsec;
}

static void check(vpContext* vpc, vpResult r, const char* what)
{
    if (r != VP_OK) {
        fprintf(stderr, "volpack_bench: %s: %s\n", what, vpGetErrorString(vpGetError(vpc)));
        exit(1);
    }
}

static int by_value(const void* a, const void* b)
{
    const double x = *(const double*)a, y = *(const double*)b;
    return x < y ? -1 : x > y;
}

int main(int argc, char** argv)
{
    if (argc < 6) {
        fprintf(stderr, "usage: volpack_bench RAW XLEN YLEN ZLEN classified|raw [SIZE FRAMES ELEVATION OUT.ppm]\n");
        return 2;
    }
    const int xlen = atoi(argv[2]), ylen = atoi(argv[3]), zlen = atoi(argv[4]);
    const int classified = strcmp(argv[5], "classified") == 0;
    if (!classified && strcmp(argv[5], "raw") != 0) {
        fprintf(stderr, "volpack_bench: mode: expected classified or raw, got %s\n", argv[5]);
        return 2;
    }
    const int size = argc > 6 ? atoi(argv[6]) : 512;
    const int frames = argc > 7 ? atoi(argv[7]) : 36;
    const double elevation = argc > 8 ? atof(argv[8]) : 15.0;
    const char* out = argc > 9 ? argv[9] : NULL;
    if (xlen <= 0 || ylen <= 0 || zlen <= 0 || size <= 0 || frames <= 0) {
        fprintf(stderr, "volpack_bench: expected positive sizes and frames\n");
        return 2;
    }
    const size_t count = (size_t)xlen * (size_t)ylen * (size_t)zlen;
    unsigned char* density = malloc(count);
    Voxel* volume = malloc(count * sizeof(Voxel));
    unsigned char* image = malloc((size_t)size * (size_t)size * 3);
    FILE* in = fopen(argv[1], "rb");
    if (!density || !volume || !image || !in || fread(density, 1, count, in) != count) {
        fprintf(stderr, "volpack_bench: %s: expected %zu bytes of 8-bit voxels\n", argv[1], count);
        return 1;
    }
    fclose(in);

    vpContext* vpc = vpCreateContext();
    const double setup0 = now_ms();
    check(vpc, vpSetVolumeSize(vpc, xlen, ylen, zlen), "vpSetVolumeSize");
    check(vpc, vpSetVoxelSize(vpc, sizeof(Voxel), 3, 2, 2), "vpSetVoxelSize");
    check(vpc, vpSetVoxelField(vpc, NORMAL_FIELD, sizeof(short), vpFieldOffset((Voxel*)0, normal), VP_NORM_MAX), "normal field");
    check(vpc, vpSetVoxelField(vpc, DENSITY_FIELD, 1, vpFieldOffset((Voxel*)0, density), 255), "density field");
    check(vpc, vpSetVoxelField(vpc, GRADIENT_FIELD, 1, vpFieldOffset((Voxel*)0, gradient), VP_GRAD_MAX), "gradient field");
    check(vpc, vpSetRawVoxels(vpc, volume, count * sizeof(Voxel), sizeof(Voxel), xlen * sizeof(Voxel),
                              (size_t)xlen * (size_t)ylen * sizeof(Voxel)), "vpSetRawVoxels");
    check(vpc, vpVolumeNormals(vpc, density, count, DENSITY_FIELD, GRADIENT_FIELD, NORMAL_FIELD), "vpVolumeNormals");

    static float density_ramp[256], gradient_ramp[VP_GRAD_MAX + 1];
    int dx[] = {0, 31, 64, 255};
    float dy[] = {0.0f, 0.0f, 0.5f, 0.9f};
    int gx[] = {0, VP_GRAD_MAX};
    float gy[] = {1.0f, 1.0f};
    vpRamp(density_ramp, sizeof(float), 4, dx, dy);
    vpRamp(gradient_ramp, sizeof(float), 2, gx, gy);
    check(vpc, vpSetClassifierTable(vpc, DENSITY_PARAM, DENSITY_FIELD, density_ramp, sizeof(density_ramp)), "density table");
    check(vpc, vpSetClassifierTable(vpc, GRADIENT_PARAM, GRADIENT_FIELD, gradient_ramp, sizeof(gradient_ramp)), "gradient table");
    check(vpc, vpSetd(vpc, VP_MIN_VOXEL_OPACITY, 0.02), "min opacity");
    if (classified) {
        check(vpc, vpClassifyVolume(vpc), "vpClassifyVolume");
    } else {
        check(vpc, vpMinMaxOctreeThreshold(vpc, DENSITY_PARAM, 4), "octree threshold");
        check(vpc, vpMinMaxOctreeThreshold(vpc, GRADIENT_PARAM, 4), "octree threshold");
        check(vpc, vpCreateMinMaxOctree(vpc, 0, 4), "vpCreateMinMaxOctree");
    }
    const double setup = now_ms() - setup0;

    static float shade_table[(VP_NORM_MAX + 1) * 3];
    check(vpc, vpSetLookupShader(vpc, 3, 1, NORMAL_FIELD, shade_table, sizeof(shade_table), 0, NULL, 0), "shader");
    check(vpc, vpSetMaterial(vpc, VP_MATERIAL0, VP_AMBIENT, VP_BOTH_SIDES, 0.18, 0.14, 0.12), "material");
    check(vpc, vpSetMaterial(vpc, VP_MATERIAL0, VP_DIFFUSE, VP_BOTH_SIDES, 0.7, 0.55, 0.48), "material");
    check(vpc, vpSetMaterial(vpc, VP_MATERIAL0, VP_SPECULAR, VP_BOTH_SIDES, 0.3, 0.3, 0.3), "material");
    check(vpc, vpSetMaterial(vpc, VP_MATERIAL0, VP_SHINYNESS, VP_BOTH_SIDES, 20.0, 0.0, 0.0), "material");
    check(vpc, vpSetLight(vpc, VP_LIGHT0, VP_DIRECTION, 0.3, 0.3, 1.0), "light");
    check(vpc, vpSetLight(vpc, VP_LIGHT0, VP_COLOR, 1.0, 1.0, 1.0), "light");
    check(vpc, vpEnable(vpc, VP_LIGHT0, 1), "light");
    check(vpc, vpSetImage(vpc, image, size, size, size * 3, VP_RGB), "vpSetImage");
    check(vpc, vpSetd(vpc, VP_MAX_RAY_OPACITY, 0.98), "max opacity");
    check(vpc, vpCurrentMatrix(vpc, VP_PROJECT), "matrix");
    check(vpc, vpIdentityMatrix(vpc), "matrix");
    check(vpc, vpWindow(vpc, VP_PARALLEL, -0.55, 0.55, -0.55, 0.55, -0.55, 0.55), "vpWindow");
    check(vpc, vpCurrentMatrix(vpc, VP_MODEL), "matrix");
    check(vpc, vpSeti(vpc, VP_CONCAT_MODE, VP_CONCAT_LEFT), "concat");

    double* ms = malloc((size_t)frames * sizeof(double));
    for (int f = 0; f < frames; ++f) {
        /* sparse's orbit: superior (+z) up, from anterior at azimuth 0, turning towards the
           patient's left. */
        check(vpc, vpIdentityMatrix(vpc), "matrix");
        check(vpc, vpRotate(vpc, VP_Z_AXIS, -360.0 * f / frames), "rotate");
        check(vpc, vpRotate(vpc, VP_X_AXIS, 90.0 - elevation), "rotate");
        const double t0 = now_ms();
        check(vpc, vpShadeTable(vpc), "vpShadeTable");
        check(vpc, classified ? vpRenderClassifiedVolume(vpc) : vpRenderRawVolume(vpc), "render");
        ms[f] = now_ms() - t0;
        if (f == 0 && out) {
            FILE* o = fopen(out, "wb");
            if (!o) {
                fprintf(stderr, "volpack_bench: cannot write %s\n", out);
                return 1;
            }
            /* VolPack's first scanline is the bottom one. */
            fprintf(o, "P6\n%d %d\n255\n", size, size);
            for (int y = size - 1; y >= 0; --y) fwrite(image + (size_t)y * (size_t)size * 3, 1, (size_t)size * 3, o);
            fclose(o);
        }
    }
    qsort(ms, (size_t)frames, sizeof(double), by_value);
    const double median = frames % 2 ? ms[frames / 2] : 0.5 * (ms[frames / 2 - 1] + ms[frames / 2]);
    printf("{\"renderer\": \"volpack %s\", \"frames\": %d, \"min_ms\": %.2f, \"median_ms\": %.2f, \"setup_ms\": %.2f}\n",
           classified ? "classified" : "raw", frames, ms[0], median, setup);
    vpDestroyContext(vpc);
    free(ms);
    free(image);
    free(volume);
    free(density);
    return 0;
}
