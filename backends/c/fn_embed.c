/* Writes a file as a C array (the frame embedded in bare-metal images). */
#include <stdio.h>

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: %s FILE\n", argv[0]); return 2; }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { fprintf(stderr, "error: cannot open %s\n", argv[1]); return 1; }
    printf("const unsigned char fn_input_data[] = {");
    int c;
    unsigned long n = 0;
    while ((c = fgetc(f)) != EOF) printf("%s%d,", (n++ % 24) ? "" : "\n", c);
    printf("\n};\nconst unsigned long fn_input_size = %luUL;\n", n);
    fclose(f);
    return 0;
}
