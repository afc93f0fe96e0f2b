"""`ns-process-data images`: camera poses from a folder of photos with pycolmap, written as the
COLMAP workspace the dataparser reads (images/, masks/, database.db, sparse/0, dense/)."""
