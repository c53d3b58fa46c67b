/* A rectangle of a JPEG decoded at 1/denom of its size through libjpeg-turbo's libjpeg API (Debian's
 * libjpeg62-turbo): the rows above the rectangle are skipped (their Huffman data is read, nothing else),
 * only the iMCU columns holding it go through the IDCT and colour conversion (jpeg_crop_scanline), and
 * decoding stops after its last row. TurboJPEG 2.1 offers neither; its lossless crop (tjTransform) reads
 * every coefficient of the image and is slower than a full decode.
 *
 * libjpeg reports errors by calling error_exit, which must not return: here it longjmps back into
 * hp_jpeg_decode_region, so no C error crosses into Rust. Warnings (corrupt data libjpeg would work
 * around) are errors too, as TurboJPEG's decoder treats them in recording::image_decode. */

#include <setjmp.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <jpeglib.h>

struct hp_error {
  struct jpeg_error_mgr pub;
  jmp_buf jump;
  char *message;
  size_t message_len;
};

static void hp_fail(j_common_ptr cinfo) {
  struct hp_error *err = (struct hp_error *)cinfo->err;
  char text[JMSG_LENGTH_MAX];
  (*cinfo->err->format_message)(cinfo, text);
  if (err->message_len > 0) {
    strncpy(err->message, text, err->message_len - 1);
    err->message[err->message_len - 1] = '\0';
  }
  longjmp(err->jump, 1);
}

static void hp_emit_message(j_common_ptr cinfo, int level) {
  if (level < 0) hp_fail(cinfo); /* a warning: corrupt data */
}

static void hp_message(char *message, size_t message_len, const char *text) {
  if (message_len > 0) {
    strncpy(message, text, message_len - 1);
    message[message_len - 1] = '\0';
  }
}

/* Decodes columns [x, x + w) and rows [y, y + h) of the image scaled by 1/denom (output pixels) into `out`
 * (w * h * 3 bytes, packed RGB, row-major). `out_size` receives the scaled image's width and height.
 * Returns 0, or -1 with a reason in `message`. */
int hp_jpeg_decode_region(const unsigned char *data, unsigned long len, unsigned int denom, unsigned int x,
                          unsigned int y, unsigned int w, unsigned int h, unsigned char *out,
                          unsigned long out_len, unsigned int *out_size, char *message,
                          size_t message_len) {
  struct jpeg_decompress_struct cinfo;
  struct hp_error err;
  /* volatile: read after a longjmp */
  volatile int created = 0;
  memset(&cinfo, 0, sizeof(cinfo));
  cinfo.err = jpeg_std_error(&err.pub);
  err.pub.error_exit = hp_fail;
  err.pub.emit_message = hp_emit_message;
  err.message = message;
  err.message_len = message_len;
  if (setjmp(err.jump)) {
    if (created) jpeg_destroy_decompress(&cinfo);
    return -1;
  }
  if (w == 0 || h == 0 || out_len / 3 / w < h) {
    hp_message(message, message_len, "empty region or output buffer too small");
    return -1;
  }
  jpeg_create_decompress(&cinfo);
  created = 1;
  jpeg_mem_src(&cinfo, data, len);
  jpeg_read_header(&cinfo, TRUE);
  cinfo.scale_num = 1;
  cinfo.scale_denom = denom;
  cinfo.out_color_space = JCS_RGB;
  jpeg_start_decompress(&cinfo);
  out_size[0] = cinfo.output_width;
  out_size[1] = cinfo.output_height;
  if (cinfo.output_components != 3 || x > cinfo.output_width || w > cinfo.output_width - x ||
      y > cinfo.output_height || h > cinfo.output_height - y) {
    snprintf(message, message_len, "region %u,%u %ux%u outside the %ux%u image (%d components)", x, y, w,
             h, cinfo.output_width, cinfo.output_height, cinfo.output_components);
    jpeg_destroy_decompress(&cinfo);
    return -1;
  }
  /* Widened to whole iMCU columns: decoded columns [x0, x0 + cw) hold the region. */
  JDIMENSION x0 = x, cw = w;
  jpeg_crop_scanline(&cinfo, &x0, &cw);
  if (y > 0 && jpeg_skip_scanlines(&cinfo, y) != y) {
    hp_message(message, message_len, "could not skip to the region's first row");
    jpeg_destroy_decompress(&cinfo);
    return -1;
  }
  JSAMPARRAY row = (*cinfo.mem->alloc_sarray)((j_common_ptr)&cinfo, JPOOL_IMAGE, cw * 3, 1);
  for (unsigned int k = 0; k < h; k++) {
    if (jpeg_read_scanlines(&cinfo, row, 1) != 1) {
      hp_message(message, message_len, "the data ended before the region's last row");
      jpeg_destroy_decompress(&cinfo);
      return -1;
    }
    memcpy(out + (size_t)k * w * 3, row[0] + (size_t)(x - x0) * 3, (size_t)w * 3);
  }
  /* The rows below are never decoded. */
  jpeg_abort_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  return 0;
}
