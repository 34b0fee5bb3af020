/* Writes files as C arrays for bare-metal images (QEMU, GAP8), which have no file system:
 *   fn_embed FRAME             the frame as fn_input_data / fn_input_size (input_data.c)
 *   fn_embed --flash FILE...   the files as the PMSIS shim's flash image (flash_data.c)
 * and back: fn_embed --uart-bytes < LOG   the bytes of a bare-metal run's `uart <hex>` lines */
#include <stdio.h>
#include <string.h>

/* `static const unsigned char <name>[] = {...};`; the byte count, or -1 when unreadable. */
static long array(const char *path, const char *name, const char *storage) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "error: cannot open %s\n", path);
        return -1;
    }
    printf("%sconst unsigned char %s[] = {", storage, name);
    int c;
    long n = 0;
    while ((c = fgetc(f)) != EOF) printf("%s%d,", (n++ % 24) ? "" : "\n", c);
    printf("%s\n};\n", n ? "" : "0");
    fclose(f);
    return n;
}

/* The UART bytes of a console log: every `uart <hex>` line, in order; other lines are skipped. */
static int uart_bytes(void) {
    char line[4096];
    while (fgets(line, sizeof line, stdin)) {
        if (strncmp(line, "uart ", 5) != 0) continue;
        for (const char *p = line + 5; p[0] && p[1] && p[0] != '\n' && p[0] != '\r'; p += 2) {
            unsigned byte;
            if (sscanf(p, "%2x", &byte) != 1) {
                fprintf(stderr, "error: bad hex in: %s", line);
                return 1;
            }
            putchar((int)byte);
        }
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 2 && strcmp(argv[1], "--uart-bytes") == 0) return uart_bytes();
    if (argc == 2 && strcmp(argv[1], "--flash") != 0) {
        long n = array(argv[1], "fn_input_data", "");
        if (n < 0) return 1;
        printf("const unsigned long fn_input_size = %ldUL;\n", n);
        return 0;
    }
    if (argc < 2 || strcmp(argv[1], "--flash") != 0) {
        fprintf(stderr, "usage: %s FRAME | %s --flash FILE... | %s --uart-bytes < LOG\n", argv[0], argv[0], argv[0]);
        return 2;
    }
    printf("#include \"pmsis.h\"\n");
    long sizes[64];
    int files = argc - 2;
    if (files > 64) {
        fprintf(stderr, "error: at most 64 flash files\n");
        return 2;
    }
    for (int i = 0; i < files; i++) {
        char name[32];
        snprintf(name, sizeof name, "file_%d", i);
        if ((sizes[i] = array(argv[2 + i], name, "static ")) < 0) return 1;
    }
    printf("const pi_shim_flash_file pi_shim_flash_files[] = {");
    for (int i = 0; i < files; i++) {
        const char *base = strrchr(argv[2 + i], '/');
        printf("\n    {\"%s\", file_%d, %ldUL},", base ? base + 1 : argv[2 + i], i, sizes[i]);
    }
    printf("%s\n};\nconst unsigned pi_shim_flash_count = %d;\n", files ? "" : "\n    {\"\", 0, 0}", files);
    return 0;
}
